import sys

from app.cli.admin import main

sys.exit(main())
