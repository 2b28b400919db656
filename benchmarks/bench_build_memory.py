"""Peak build memory per DOF and mode: the constant behind ``FICTUS_BUILD_BYTES_PER_DOF_MODE``.

Each (DOFs, modes) case runs in a fresh process: a plate-like lattice
(:mod:`app.examples.lattice`) is generated, then the fictitious-mass modes
(Eq. 1) and the basic reduced model (Eqs. 6-10) are built.  The table gives
the growth of the process's peak resident memory (VmHWM) over the build,
and that growth divided by DOFs x modes.  The service refuses, at model
creation, a build whose estimate (constant x DOFs x modes) exceeds
``FICTUS_MAX_BUILD_BYTES``.

Usage::

    python benchmarks/bench_build_memory.py [--cases 20000x20,20000x60,50000x40]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _hwm_bytes() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmHWM")


def _worker(n_dof: int, n_modes: int) -> dict:
    import scipy.sparse as sp

    from app.examples.lattice import lattice_model
    from app.numerics.fm import build_reduced_model, fictitious_mass_modes
    from app.numerics.variations import spring_family

    lm = lattice_model(n_dof, seed=1)
    i, j = lm.spring_dofs
    fam = spring_family("k_pitch", lm.n, i, j, nominal=lm.spring_stiffness)
    Mf = sp.csr_matrix(([6.0 * float(lm.M.diagonal()[j])], ([i], [i])), shape=(lm.n, lm.n))
    before = _hwm_bytes()
    modes = fictitious_mass_modes(lm.K, lm.M, Mf, n_modes)
    build_reduced_model(lm.K, lm.M, Mf, modes, [fam], [lm.spring_stiffness])
    grew = _hwm_bytes() - before
    return {"n": lm.n, "nnz": int(lm.K.nnz), "modes": n_modes, "grew_mb": grew / 2**20,
            "bytes_per_dof_mode": grew / (lm.n * n_modes)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="20000x20,20000x60,50000x40")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        n, m = (int(float(x)) for x in args.worker.split("x"))
        print(json.dumps(_worker(n, m)))
        return
    print(f"{'DOFs':>8} {'nnz(K)':>9} {'modes':>6} {'build peak growth MB':>21} {'bytes/(DOF*mode)':>17}")
    for case in args.cases.split(","):
        out = subprocess.run([sys.executable, __file__, "--worker", case], capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{r['n']:>8} {r['nnz']:>9} {r['modes']:>6} {r['grew_mb']:>21.1f} {r['bytes_per_dof_mode']:>17.1f}")


if __name__ == "__main__":
    main()
