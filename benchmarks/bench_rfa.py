"""Timing and accuracy of the Minimum-State and Roger RFAs (Eq. 13).

Synthetic but realistic GAFs: strip theory (Theodorsen sections) on a tapered
cantilever beam wing, projected on random smooth modal shapes, plus one
control-like column (a spanwise-varying twist distribution) so that
``n_cols = n + 1``.  Run::

    python benchmarks/bench_rfa.py

and read one table row per case: fit times, iterations, aerodynamic states
and the largest / RMS normalized errors of the Minimum-State fit with the
default variable-projection Gauss-Newton solver and with alternating least
squares (``solver="als"``), and of Roger's method.

The kernels work on many small dense matrices, where a multi-threaded BLAS
only adds synchronization cost (on a loaded 2-core machine a 160 x 160
Cholesky factorization took 200 ms instead of 0.1 ms); the benchmark
therefore pins BLAS to one thread unless the caller set it.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.numerics.rfa import fit_minimum_state, fit_roger  # noqa: E402
from app.numerics.strip import clamped_beam_dof_map, strip_theory_gaf  # noqa: E402

LAG_ROOTS = np.array([-0.04, -0.1, -0.2, -0.35, -0.55, -0.8, -1.1, -1.5])  # 8 lags
K_TAB = np.concatenate([[0.0], np.geomspace(0.02, 1.5, 13)])  # 14 reduced frequencies


def synthetic_gaf(n_modes: int, seed: int = 0, n_nodes: int = 31) -> np.ndarray:
    """Modal strip-theory GAFs ``(14, n_modes, n_modes + 1)`` of a tapered wing."""
    rng = np.random.default_rng(seed)
    span, b_root, b_tip = 3.0, 0.5, 0.2
    y = np.linspace(0.0, span, n_nodes)
    b = np.interp(y, [0.0, span], [b_root, b_tip])
    a = np.interp(y, [0.0, span], [-0.3, 0.0])
    dof_map, n_dof = clamped_beam_dof_map(n_nodes)
    Q = strip_theory_gaf(K_TAB, y, b, a, dof_map, n_dof, b_ref=b_root)
    eta = y / span
    phi = np.zeros((n_dof, n_modes + 1))
    for j in range(n_modes + 1):
        # Random polynomial shapes vanishing at the clamped root.
        cw = rng.normal(size=5) / np.arange(1, 6)
        ct = rng.normal(size=4) / np.arange(1, 5)
        pw = np.polynomial.Polynomial(np.concatenate([[0.0, 0.0], cw]))
        pt = np.polynomial.Polynomial(np.concatenate([[0.0], ct]))
        for i in range(1, n_nodes):
            w, beta, theta = dof_map[i]
            phi[w, j] = pw(eta[i])
            phi[beta, j] = pw.deriv()(eta[i]) / span
            phi[theta, j] = pt(eta[i]) * 0.3
    return phi[:, :n_modes].T @ Q @ phi


def _timed(fn, repeat=3):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    print(f"{len(K_TAB)} tabulated k in [0, {K_TAB[-1]}], {LAG_ROOTS.size} lag roots")
    header = (
        f"{'modes':>5} {'cols':>4} | {'solver':>12} {'s':>7} {'iter':>5} {'states':>6} {'J':>11}"
        f" {'max err':>9} {'rms err':>9}"
    )
    print(header)
    print("-" * len(header))
    for n_modes in (14, 20):
        Q = synthetic_gaf(n_modes)
        for solver in ("gauss_newton", "als"):
            t_ms, ms = _timed(lambda: fit_minimum_state(K_TAB, Q, LAG_ROOTS, solver=solver))
            print(
                f"{n_modes:>5} {Q.shape[2]:>4} | {solver:>12} {t_ms:7.3f} {ms.history.size - (solver == 'gauss_newton'):>5}"
                f" {ms.n_states:>6} {ms.history[-1]:11.5e}"
                f" {ms.worst_error:9.2e} {np.sqrt((ms.rms_error**2).mean()):9.2e}"
            )
        t_r, rg = _timed(lambda: fit_roger(K_TAB, Q, LAG_ROOTS, constraints="k0_kf"))
        print(
            f"{n_modes:>5} {Q.shape[2]:>4} | {'roger':>12} {t_r:7.3f} {'-':>5} {rg.n_states:>6} {'':>11}"
            f" {rg.worst_error:9.2e} {np.sqrt((rg.rms_error**2).mean()):9.2e}"
        )
    # Errors of Roger with fewer lags, for a states-versus-error comparison.
    Q = synthetic_gaf(14)
    print("\nstates vs max normalized error, 14 modes")
    print(f"{'lags':>4} | {'MS states':>9} {'MS err':>9} | {'Roger states':>12} {'Roger err':>9}")
    for m in (1, 2, 4, 6, 8):
        roots = LAG_ROOTS[np.round(np.linspace(0, LAG_ROOTS.size - 1, m)).astype(int)]
        ms = fit_minimum_state(K_TAB, Q, roots)
        rg = fit_roger(K_TAB, Q, roots, constraints="k0_kf")
        print(f"{m:>4} | {ms.n_states:>9} {ms.worst_error:9.2e} | {rg.n_states:>12} {rg.worst_error:9.2e}")


if __name__ == "__main__":
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    main()
