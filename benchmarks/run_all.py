"""Run every benchmark in turn and print their tables: ``python benchmarks/run_all.py``."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = ["bench_build.py", "bench_build_memory.py", "bench_build_progress.py", "bench_query.py", "bench_rfa.py",
           "bench_rfa_auto.py", "bench_flutter.py", "bench_stability.py", "bench_sweep.py", "bench_tracking.py",
           "bench_fm_vs_direct.py", "bench_closed_loop.py", "bench_flutter_trust.py", "bench_dlm.py", "bench_fanout.py"]

if __name__ == "__main__":
    argparse.ArgumentParser(description=__doc__.splitlines()[0].strip("`: ") + "; each script takes --help too.").parse_args()
    failed = []
    for name in SCRIPTS:
        path = HERE / name
        if not path.exists():
            continue
        print(f"\n### {name}\n", flush=True)
        if subprocess.call([sys.executable, str(path)], cwd=HERE) != 0:
            failed.append(name)
    sys.exit(1 if failed else 0)
