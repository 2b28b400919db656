"""Build-time and memory benchmark of the fictitious-mass reduced model on realistic FE meshes.

For every model and every factorization backend a fresh Python process
generates the mesh (:mod:`app.examples.meshes`: a free-free shell tube of
6-DOF flat shells with massless rotations, or a hex8 brick), computes
``n_modes`` fictitious-mass modes (Eq. 1, shift-invert Lanczos) with a
fictitious mass at one end of a diametral strut, and builds the basic
reduced model (Eqs. 6-10, projections and the residual Gram factor).

The table gives the build time (modes + reduced model; mesh generation
excluded) as wall and CPU seconds, the peak resident memory of that process
(``ru_maxrss``, mesh generation included) and the build time as a ratio to a
reference measured in the same run just before each case: one dense
Cholesky factorization of a fixed 3000 x 3000 SPD matrix on one thread
(wall time for the wall ratio, CPU time for the CPU ratio), so that runs on
machines of different speed or load can be compared.  On a shared, loaded
machine the CPU columns are the meaningful ones; the targets are wall times
of a quiet machine, where wall <= CPU (the factorization runs threaded).

Usage::

    python benchmarks/bench_build.py [--models shell:1e4,shell:1e5,brick:1e5]
                                     [--backends pardiso,cholmod,splu] [--n-modes 20]

``--models`` also accepts ``shell:5e5`` and ``brick:5e5`` (not run by default).
SuperLU is only run on shell models unless named in ``--backends``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: (wall s, peak RSS GB) targets by model.
TARGETS = {"shell:1e5": (10.0, 1.0), "shell:5e5": (45.0, 4.0), "brick:1e5": (40.0, 2.0)}
DEFAULT_MODELS = "shell:1e4,shell:1e5,brick:1e4,brick:1e5"


def _rss_now_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _worker(model: str, backend: str, n_modes: int) -> dict:
    import numpy as np
    import scipy.sparse as sp

    from app.examples.meshes import mesh_model
    from app.numerics.fm import build_reduced_model, fictitious_mass_modes
    from app.numerics.variations import spring_family

    kind, size = model.split(":")
    t = time.perf_counter()
    m = mesh_model(kind, int(float(size)))
    t_mesh = time.perf_counter() - t
    rss_mesh = _rss_now_mb()
    i, j = m.strut_dofs
    fam = spring_family("k_strut", m.n, i, j, nominal=0.0)
    # a fictitious mass of ten node masses at one end of the strut
    Mf = sp.csr_matrix(([10.0 * float(m.M.diagonal()[i])], ([i], [i])), shape=(m.n, m.n))

    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t = time.perf_counter()
    modes = fictitious_mass_modes(m.K, m.M, Mf, n_modes, backend=backend)
    t_modes = time.perf_counter() - t
    t = time.perf_counter()
    build_reduced_model(m.K, m.M, Mf, modes, [fam], [0.0])
    t_model = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    return {
        "model": model,
        "n": m.n,
        "nnz": int(m.K.nnz),
        "backend": modes.backend,
        "t_mesh": t_mesh,
        "t_modes": t_modes,
        "t_build": t_modes + t_model,
        "cpu_build": (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime),
        "n_solves": modes.n_iterations,
        "n_rigid": int(np.sum(modes.omega_f == 0)),
        "omega_1": float(modes.omega_f[modes.omega_f > 0][0]),
        "max_eig_residual": float(modes.eig_residuals.max()),
        "rss_mesh_mb": rss_mesh,
        # Linux reports kilobytes
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def _run_case(model: str, backend: str, n_modes: int, timeout: float) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", model, backend, str(n_modes)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"model": model, "backend": backend, "error": f"timeout after {timeout:.0f} s"}
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return {"model": model, "backend": backend, "error": tail[:80]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _reference_seconds() -> tuple[float, float]:
    """Median wall and CPU time of one dense 3000 x 3000 Cholesky factorization on one thread."""
    import numpy as np
    import scipy.linalg as sla
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(0)
    X = rng.standard_normal((3000, 3000))
    A = X @ X.T + 3000 * np.eye(3000)
    wall, cpu = [], []
    with threadpool_limits(1):
        for _ in range(3):
            t, c = time.perf_counter(), time.process_time()
            sla.cho_factor(A, check_finite=False)
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
    return float(np.median(wall)), float(np.median(cpu))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default=DEFAULT_MODELS, help="comma-separated kind:size (shell, brick)")
    parser.add_argument("--n-modes", type=int, default=20, help="number of fictitious-mass modes")
    parser.add_argument("--backends", default=None, help="comma-separated (default: all available)")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds per case")
    parser.add_argument("--worker", nargs=3, metavar=("MODEL", "BACKEND", "N_MODES"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.worker:
        model, backend, n_modes = args.worker
        print(json.dumps(_worker(model, backend, int(n_modes))))
        return 0

    from app.numerics.factor import available_backends

    models = [s.strip() for s in args.models.split(",") if s.strip()]
    explicit = args.backends is not None
    backends = args.backends.split(",") if explicit else available_backends()
    print(f"n_modes = {args.n_modes}; reference 'ref' = one dense 3000^2 Cholesky on 1 thread, "
          f"measured before each case; mesh generation excluded from 'build', included in 'peak RSS'")
    header = (f"{'model':>10} {'DOF':>8} {'nnz(K)':>10} {'backend':>8} {'build s':>8} {'x ref':>6} "
              f"{'CPU s':>7} {'x ref':>6} {'ref ms':>11} {'peak RSS MB':>11} {'solves':>6} "
              f"{'target':>10} {'wall':>4} {'CPU':>4}")
    print(header)
    print("-" * len(header))
    for model in models:
        for backend in backends:
            if backend == "splu" and not explicit and not model.startswith("shell"):
                continue
            ref_wall, ref_cpu = _reference_seconds()
            r = _run_case(model, backend, args.n_modes, args.timeout)
            if "error" in r:
                print(f"{r['model']:>10} {'':>8} {'':>10} {r['backend']:>8}  failed: {r['error']}")
                sys.stdout.flush()
                continue
            target = TARGETS.get(model)
            verdict = ["", "", ""]
            if target:
                mem_ok = r["peak_rss_mb"] <= 1024 * target[1]
                verdict = [f"{target[0]:.0f}s/{target[1]:.0f}GB",
                           "ok" if mem_ok and r["t_build"] <= target[0] else "MISS",
                           "ok" if mem_ok and r["cpu_build"] <= target[0] else "MISS"]
            print(f"{r['model']:>10} {r['n']:>8} {r['nnz']:>10} {r['backend']:>8} {r['t_build']:>8.2f} "
                  f"{r['t_build'] / ref_wall:>6.0f} {r['cpu_build']:>7.2f} {r['cpu_build'] / ref_cpu:>6.0f} "
                  f"{f'{ref_wall * 1e3:.0f}/{ref_cpu * 1e3:.0f}':>11} {r['peak_rss_mb']:>11.0f} "
                  f"{r['n_solves']:>6} {verdict[0]:>10} {verdict[1]:>4} {verdict[2]:>4}")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
