"""Timing of the stability kernels on a 14-mode, 8-lag model.

Run ``python benchmarks/bench_flutter.py``.  The model has the size of the
paper's fictitious-mass example (14 modes, 8 lag roots -0.1 ... -2, 14
tabulated k in 0..1.5); its aerodynamics is a synthetic Eq. 13 function, so
the p-k method on the tabulated values and the state-space model describe the
same system and must meet at the same flutter point.

The second case is the bundled wing + tip-store FM model (the example's
realistic spectrum with close roots, matched flight at sea level): the
single search on the nominal spring and a sweep of the store pitch spring
``k_theta`` over 3 % ... 2100 % of nominal (the paper's move limits), with a
spot check that the sweep equals the single search per variation.  Timings
are printed next to the cost of one 36 x 36 ``eigvals`` measured in the same
run, since the machine may be shared.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from app.numerics.stability import flutter_search, flutter_sweep, pk_flutter, root_locus  # noqa: E402
from app.numerics.statespace import AeroelasticSystem  # noqa: E402

#: Natural frequencies (Hz) of the paper's coupled AFW case (Table 2, modes 2-14 plus one).
FREQ_HZ = np.array([7.02, 7.86, 13.07, 16.16, 27.41, 38.27, 39.64, 41.14, 49.92, 51.64, 57.50, 59.64, 71.63, 80.0])
#: The paper's 8 aerodynamic lag roots.
LAGS = np.array([-0.1, -0.2, -0.35, -0.55, -0.8, -1.1, -1.5, -2.0])


def build_model(seed: int = 1):
    """Synthetic 14-mode system; returns (system, k_tab, Q_tab, V)."""
    rng = np.random.default_rng(seed)
    n, m = FREQ_HZ.size, LAGS.size
    omega = 2 * np.pi * FREQ_HZ
    GM = np.eye(n)
    GK = np.diag(omega**2)
    GB = np.diag(2 * 0.005 * omega)  # g = 2 zeta = 0.01
    b, V = 10.0, 8000.0  # in, in/s
    # Aerodynamic stiffness: destabilizing skew coupling between neighbouring modes.
    A0 = 0.05 * rng.standard_normal((n, n))
    for i in range(n - 1):
        A0[i, i + 1] += 1.5
        A0[i + 1, i] -= 1.5
    A0 *= 40.0
    A1 = 40.0 * (np.eye(n) * 1.0 + 0.05 * rng.standard_normal((n, n)))
    A2 = 40.0 * 0.02 * np.eye(n)
    D = 40.0 * 0.1 * rng.standard_normal((n, m))
    E = 0.1 * rng.standard_normal((m, n))
    sys_ = AeroelasticSystem(GM, GB, GK, A0, A1, A2, D, E, LAGS, b=b, k_range=(0.0, 1.5))
    k_tab = np.linspace(0.0, 1.5, 14)
    s = 1j * k_tab
    Q_tab = (A0 + A1 * s[:, None, None] + A2 * (s**2)[:, None, None]
             + np.einsum("il,kl,lj->kij", D, s[:, None] / (s[:, None] - LAGS), E))
    return sys_, k_tab, Q_tab, V


def _times(fn, reps):
    t = []
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        t.append(time.perf_counter() - t0)
    return np.array(t), out


def _variations(sys_, n_var: int, seed: int = 3):
    """Random modal stiffness variations (Eq. 17 with a diagonal phi^T dK phi), factors 0.7 ... 1.4."""
    rng = np.random.default_rng(seed)
    scale = rng.uniform(0.7, 1.4, (n_var, sys_.n))
    GK = np.einsum("vi,ij->vij", scale, sys_.GK)
    return np.broadcast_to(sys_.GM, GK.shape), np.broadcast_to(sys_.GB, GK.shape), GK


def build_wing_model():
    """The bundled wing + tip-store FM model (14 modes, 8 lags), basic case at the nominal spring.

    Returns ``(reduced, basic_aero, system, k_theta)``: realistic spectra with
    close roots, a lag-branch divergence and two flutter crossings in
    ``V = 1 ... 110`` at sea-level density.
    """
    from app.examples.bundled import example_aero, example_wing
    from app.numerics.aeroelastic import fit_basic_aero, project_gaf, structural_matrices
    from app.numerics.fm import build_reduced_model, fictitious_mass_modes, solve_variations
    from app.numerics.variations import spring_family

    w = example_wing()
    ex = example_aero(w)
    Mf = w.fictitious_mass(2 * w.properties["store_inertia"])
    i, j = w.spring_dofs
    modes = fictitious_mass_modes(w.K, w.M, Mf, 14)
    red = build_reduced_model(w.K, w.M, Mf, modes, [spring_family("k", w.n_dof, i, j, nominal=w.k_theta)],
                              np.array([w.k_theta]))
    Qb = project_gaf(red.phi_b, ex["Q"], w.n_dof)
    ba = fit_basic_aero(ex["k"], Qb, b=ex["semichord"], mach=0, omega_b=red.omega_b, zeta=red.zeta, n_lags=8)
    GM, GB, GK = structural_matrices(solve_variations(red, np.array([[w.k_theta]])))
    sys_ = AeroelasticSystem.from_rfa(GM[0], GB[0], GK[0], ba.rfa, ba.b, k_range=ba.k_range)
    return red, ba, sys_, float(w.k_theta)


def wing_case(reps: int = 30, n_var: int = 1000) -> None:
    """flutter_search p50 on the wing model and a sweep of ``k_theta`` over 3 % ... 2100 % of nominal."""
    from app.numerics.aeroelastic import structural_matrices
    from app.numerics.fm import solve_variations

    red, ba, sys_, k_theta = build_wing_model()
    kw = dict(condition="matched", rho=1.225, V_range=(1.0, 110.0))
    ms = 1e3
    t_fs, res = _times(lambda: flutter_search(sys_, **kw), reps)
    kt = k_theta * np.geomspace(0.03, 21.0, n_var)  # log-uniform spring stiffness, paper's -97 % ... +2000 %
    GM, GB, GK = structural_matrices(solve_variations(red, kt[:, None]))
    r = ba.rfa
    t_sw, sw = _times(lambda: flutter_sweep(GM, GB, GK, r.A0, r.A1, r.A2, r.D, r.E, r.R, ba.b, k_range=ba.k_range,
                                            **kw), 1)
    print(f"wing + store FM model: N = {sys_.n_states} states")
    print(f"{'flutter_search (wing, matched, V 1-110)':48s} {np.percentile(t_fs, 50) * ms:10.2f} "
          f"{np.percentile(t_fs, 99) * ms:10.2f}")
    print(f"{f'flutter_sweep (wing, {n_var} k_theta), total':48s} {t_sw[0] * ms:10.1f} "
          f"{'':>10s}  ({t_sw[0] * ms / n_var:.2f} ms per variation)")
    f = res.flutter
    print(f"locus points {res.root_locus.q.size}, unresolved steps {res.root_locus.unresolved_steps}; "
          f"sweep unresolved steps {int(sw.unresolved_steps.sum())}")
    print(f"crossings: {[(c.kind, c.direction, round(c.q, 2), round(c.freq_hz, 3), c.mode) for c in res.crossings]}")
    if f is not None:
        print(f"q_F = {f.q:.2f}, f_F = {f.freq_hz:.3f} Hz, mode {f.mode}")
    # Spot check: the sweep equals the single search per variation.
    worst = 0.0
    for i in np.linspace(0, n_var - 1, 8).astype(int):
        one = flutter_search(AeroelasticSystem(GM[i], GB[i], GK[i], r.A0, r.A1, r.A2, r.D, r.E, r.R, b=ba.b,
                                               k_range=ba.k_range), **kw)
        if one.flutter is not None:
            worst = max(worst, abs(one.flutter.q - sw.q_F[i]) / one.flutter.q)
        elif np.isfinite(sw.q_F[i]):
            worst = np.inf
    print(f"sweep vs flutter_search (8 variations): max |dq_F|/q_F = {worst:.1e}")


def _eig_cost_ms(n: int = 36, count: int = 400) -> float:
    """Median cost of one n x n eigvals in a stacked call (ms), the unit the kernels spend."""
    A = np.random.default_rng(0).standard_normal((count, n, n))
    t, _ = _times(lambda: np.linalg.eigvals(A), 5)
    return float(np.median(t)) * 1e3 / count


def main(reps: int = 30, n_var: int = 1000) -> None:
    print(f"one 36 x 36 eigvals: {_eig_cost_ms():.3f} ms")
    sys_, k_tab, Q_tab, V = build_model()
    q_range = (0.0, 40.0)
    ms = 1e3
    t_fs, res = _times(lambda: flutter_search(sys_, q_range, V=V), reps)
    t_rl, loc = _times(lambda: root_locus(sys_, q_range, V=V, n_points=200), max(reps // 3, 5))
    t_pk, res_pk = _times(lambda: pk_flutter(sys_.GM, sys_.GB, sys_.GK, k_tab, Q_tab, sys_.b, q_range,
                                             V=V, n_points=41), max(reps // 6, 3))
    GM, GB, GK = _variations(sys_, n_var)
    t_sw, sw = _times(lambda: flutter_sweep(GM, GB, GK, sys_.A0, sys_.A1, sys_.A2, sys_.D, sys_.E, sys_.R,
                                            sys_.b, q_range, V=V, k_range=sys_.k_range), 1)
    f, fp = res.flutter, res_pk.flutter
    print(f"model: n = {sys_.n} modes, m = {sys_.m} lag states, N = {sys_.n_states} states")
    print(f"{'case':48s} {'p50 [ms]':>10s} {'p99 [ms]':>10s}")
    print(f"{'flutter_search (default grid + refinement)':48s} {np.percentile(t_fs, 50) * ms:10.2f} "
          f"{np.percentile(t_fs, 99) * ms:10.2f}")
    print(f"{'root_locus (200 pts)':48s} {np.percentile(t_rl, 50) * ms:10.2f} {np.percentile(t_rl, 99) * ms:10.2f}")
    print(f"{'pk_flutter (41 pts)':48s} {np.percentile(t_pk, 50) * ms:10.2f} {np.percentile(t_pk, 99) * ms:10.2f}")
    print(f"{f'flutter_sweep ({n_var} variations), total':48s} {t_sw[0] * ms:10.1f} "
          f"{'':>10s}  ({t_sw[0] * ms / n_var:.2f} ms per variation)")
    print(f"root locus points after refinement: {loc.q.size} (unresolved steps {loc.unresolved_steps})")
    print(f"sweep: {np.isfinite(sw.q_F).sum()} of {n_var} variations flutter in range, "
          f"unresolved steps {int(sw.unresolved_steps.sum())}")
    if f is None or fp is None:
        print("no flutter in range", f, fp)
        return
    print(f"{'':14s} {'q_F':>12s} {'f_F [Hz]':>10s} {'k_F':>8s} {'mode':>5s} {'time [ms]':>10s}")
    print(f"{'state-space':14s} {f.q:12.6f} {f.freq_hz:10.4f} {f.k:8.4f} {f.mode!s:>5s} "
          f"{np.percentile(t_fs, 50) * ms:10.2f}")
    print(f"{'p-k':14s} {fp.q:12.6f} {fp.freq_hz:10.4f} {fp.k:8.4f} {fp.mode!s:>5s} "
          f"{np.percentile(t_pk, 50) * ms:10.2f}")
    print(f"relative difference q_F: {abs(f.q - fp.q) / fp.q:.2e}, f_F: {abs(f.freq_hz - fp.freq_hz) / fp.freq_hz:.2e}")
    print(f"crossings (state-space): {[(c.kind, c.direction, round(c.q, 4)) for c in res.crossings]}")
    print(f"spurious (outside k range): {len(res.spurious)}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=30, help="repetitions of the timed single-case kernels")
    ap.add_argument("--variations", type=int, default=1000, help="variations in the synthetic sweep")
    args = ap.parse_args()
    main(args.reps, args.variations)
    wing_case()
