"""Command lines: ``fictus`` (the API client, :mod:`app.cli.fictus`, one module per
command group) and the administration commands run as ``python -m app``
(:mod:`app.cli.admin`: migrations, tenants and keys, the embedded server)."""
