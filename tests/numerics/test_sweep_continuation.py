"""Flutter sweeps continued along the sweep against the per-variation search and the sweep tracked at every variation.

The per-variation :func:`flutter_search` (25-point tracked locus, every crossing located) is the
independent reference; tolerances: crossing ``q`` and frequency within ``2 q_rtol`` relative
(both sides converge to ``q_rtol``), identical modes and the same variations with / without flutter
and divergence.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.numerics.stability import flutter_search, flutter_sweep
from app.numerics.stability import continuation as cont
from app.numerics.stability.path import _q_bounds
from app.numerics.stability.stacks import _sweep_inputs
from app.numerics.statespace import AeroelasticSystem

Q_RTOL = 1e-6


def _reference(systems, **kw):
    """Per-variation flutter_search: q_F, omega_F, mode, q_D (NaN / -1 where none)."""
    out = {k: np.full(len(systems), np.nan) for k in ("q_F", "omega_F", "q_D")}
    out["mode"] = np.full(len(systems), -1)
    for i, s in enumerate(systems):
        res = flutter_search(s, q_rtol=Q_RTOL, **kw)
        f, d = res.flutter, res.divergence
        if f is not None:
            out["q_F"][i], out["omega_F"][i], out["mode"][i] = f.q, f.omega, f.mode if f.mode is not None else -1
        if d is not None:
            out["q_D"][i] = d.q
    return out


def _assert_same(res, ref, rtol=2 * Q_RTOL):
    for key in ("q_F", "omega_F", "q_D"):
        got = getattr(res, key)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(ref[key]), err_msg=key)
        np.testing.assert_allclose(got, ref[key], rtol=rtol, err_msg=key)
    np.testing.assert_array_equal(res.mode, ref["mode"])


@pytest.fixture(scope="module")
def example_sweep():
    """The bundled example (Roger's fit, 3 lag roots) over a 700:1 pitch-spring range, matched sea-level flight."""
    from app.examples.bundled import EXAMPLE_RFA
    from app.examples.wing import make_wing_store
    from app.examples.wing_aero import fm_aeroelastic_model
    from app.numerics.fm import solve_variations

    wing = make_wing_store()
    fm = fm_aeroelastic_model(wing, lag_roots=-np.abs(np.asarray(EXAMPLE_RFA["lag_roots"])))
    ks = wing.k_theta * np.geomspace(0.03, 21.0, 160)
    sol = solve_variations(fm.reduced, ks[:, None])
    return fm, ks, sol


def test_continued_sweep_of_the_example_equals_the_per_variation_search(example_sweep):
    fm, ks, sol = example_sweep
    r = fm.rfa
    k_range = (float(fm.k[0]), float(fm.k[-1]))
    flight = dict(condition="matched", rho=1.225, V_range=(1.0, 110.0))
    args = (sol.GM_ba, sol.GB_ba(), sol.GK_ba, r.A0, r.A1, r.A2, r.D, r.E, r.R, fm.b)
    res = flutter_sweep(*args, k_range=k_range, q_rtol=Q_RTOL, workers=1, **flight)
    tracked = flutter_sweep(*args, k_range=k_range, q_rtol=Q_RTOL, workers=1, continuation=False, **flight)
    GB = sol.GB_ba()
    systems = [AeroelasticSystem(sol.GM_ba[i], GB[i], sol.GK_ba[i], r.A0, r.A1, r.A2, r.D, r.E, r.R, b=fm.b,
                                 k_range=k_range) for i in range(ks.size)]
    ref = _reference(systems, **flight)
    assert np.isfinite(ref["q_F"]).all() and len(set(ref["mode"].tolist())) >= 2, "the sweep switches flutter mode"
    _assert_same(res, ref)
    _assert_same(tracked, ref)
    np.testing.assert_array_equal(res.n_crossings, tracked.n_crossings)
    np.testing.assert_array_equal(res.mode_D, tracked.mode_D)
    np.testing.assert_allclose(res.k_F, tracked.k_F, rtol=2 * Q_RTOL)


def _hump_family(n=100, window=(40, 56)):
    """Two coupled modes fluttering at q ~ 1.5, and a third mode (omega = 10-14) whose damping ``beta_3 - q`` crosses
    zero at ``q = beta_3``: 3.02 (just outside the range q <= 3) except in a dip strictly inside ``window``,
    where it reaches 1.02 and mode 3 flutters first."""
    i = np.arange(n)
    mid, half = 0.5 * (window[0] + window[1]), 0.25 * (window[1] - window[0])
    beta3 = 3.02 - 2.0 * np.exp(-(((i - mid) / half) ** 2))
    GM = np.broadcast_to(np.eye(3), (n, 3, 3))
    GB = np.zeros((n, 3, 3))
    GB[:, 0, 0] = GB[:, 1, 1] = 0.02
    GB[:, 2, 2] = beta3
    # A drift of the third frequency along the sweep makes it a path (the given order is kept).
    GK = np.zeros((n, 3, 3))
    GK[:, 0, 0], GK[:, 1, 1], GK[:, 2, 2] = 1.0, 4.0, 100.0 * (1.0 + i / n)
    A0 = np.zeros((3, 3))
    A0[0, 1], A0[1, 0] = 1.0, -1.0
    A1 = np.diag([0.0, 0.0, -1.0])
    aero = (A0, A1, np.zeros((3, 3)), np.zeros((3, 0)), np.zeros((0, 3)), np.zeros(0), 1.0)
    return GM, GB, GK, aero, beta3


def test_the_guard_finds_a_crossing_that_exists_only_between_two_anchors():
    GM, GB, GK, aero, beta3 = _hump_family()
    n = beta3.size
    anchors = np.unique(np.r_[np.arange(0, n, cont._ANCHOR_STEP), n - 1])
    inside = np.flatnonzero(beta3 < 1.5)
    lo = anchors[np.searchsorted(anchors, inside[0]) - 1]
    assert inside.size and np.all((inside > lo) & (inside < anchors[np.searchsorted(anchors, inside[0])])), \
        "the mode-3 crossings lie strictly between two anchors"
    systems = [AeroelasticSystem(GM[i], GB[i], GK[i], *aero) for i in range(n)]
    ref = _reference(systems, q_range=(0.0, 3.0), V=1.0)
    assert np.all(ref["mode"][inside] == 3) and np.all(ref["mode"][np.setdiff1d(np.arange(n), inside)] != 3)
    np.testing.assert_allclose(ref["q_F"][inside], beta3[inside], rtol=1e-6)

    res = flutter_sweep(GM, GB, GK, *aero, (0.0, 3.0), V=1.0, q_rtol=Q_RTOL, workers=1)
    _assert_same(res, ref)

    # Without the margin guard the anchors agree (same crossings, smooth q_F) and the continuation
    # reports the mode 1-2 flutter for the variations in the dip: the guard is what finds mode 3.
    bt = _sweep_inputs(GM, GB, GK, *aero, "nonmatched", 1.0, None)
    q_lo, q_hi = _q_bounds(bt, (0.0, 3.0), None)
    blind = cont._sweep_continued(bt, q_lo, q_hi, None, 12, Q_RTOL, 1, guard=False)
    assert np.all(blind.mode[inside] != 3)
    assert np.all(blind.q_F[inside] > 1.4)


def test_small_and_unordered_sweeps():
    """Below the continuation threshold every variation is tracked; a shuffled sweep is sorted along its path."""
    GM, GB, GK, aero, beta3 = _hump_family(n=60, window=(10, 14))
    full = flutter_sweep(GM, GB, GK, *aero, (0.0, 3.0), V=1.0, workers=1, continuation=False)
    perm = np.random.default_rng(0).permutation(beta3.size)
    shuffled = flutter_sweep(GM[perm], GB[perm], GK[perm], *aero, (0.0, 3.0), V=1.0, workers=1)
    np.testing.assert_allclose(shuffled.q_F, full.q_F[perm], rtol=2 * Q_RTOL)
    np.testing.assert_array_equal(shuffled.mode, full.mode[perm])
    few = flutter_sweep(GM[:5], GB[:5], GK[:5], *aero, (0.0, 3.0), V=1.0, workers=1)
    np.testing.assert_array_equal(few.q_F, full.q_F[:5])


def test_closed_loop_sweep_is_continued_and_equals_the_per_variation_search(monkeypatch):
    """The flap wing's closed loop (tip pitch-rate feedback, 6-lag Minimum-State fit), 40 spring
    values: the sweep is continued between anchors (fewer variations tracked than swept) and each
    variation's answer is :func:`closed_loop_flutter`'s within 2 q_rtol, with identical modes."""
    import dataclasses

    from app.examples.wing import make_wing_store
    from app.examples.wing_control import fm_closed_loop_model, pitch_rate_law
    from app.numerics.control import closed_loop_flutter, closed_loop_flutter_sweep
    from app.numerics.rfa import fit_minimum_state
    from app.numerics.stability import sweep as sweep_mod

    wing = make_wing_store()
    fm = fm_closed_loop_model(wing)
    fm = dataclasses.replace(fm, rfa=fit_minimum_state(fm.k, fm.Q_b, n_lags=6))
    ms = [fm.model(k) for k in wing.k_theta * np.geomspace(0.03, 21.0, 40)]
    s0, law = ms[0].system, pitch_rate_law(0.02)
    flight = dict(V_range=(1.0, 110.0), condition="matched", rho=1.225)
    tracked = []
    core = cont._sweep_core

    def spy(bt, *a, **k):
        tracked.append(bt.GM.shape[0])
        return core(bt, *a, **k)

    monkeypatch.setattr(cont, "_sweep_core", spy)
    stack = [np.stack([getattr(m.system, f) for m in ms]) for f in ("GM", "GB", "GK")]
    res = closed_loop_flutter_sweep(*stack, s0.A0, s0.A1, s0.A2, s0.D, s0.E, s0.R, s0.b, [ms[0].actuator],
                                    ms[0].C_s, law, M_cb=np.stack([m.M_cb for m in ms]), k_range=s0.k_range,
                                    q_rtol=Q_RTOL, workers=1, **flight)
    assert 0 < sum(tracked) < len(ms)
    assert sweep_mod._sweep_core is not spy
    ref = {k: np.full(len(ms), np.nan) for k in ("q_F", "omega_F", "q_D")}
    ref["mode"] = np.full(len(ms), -1)
    for i, m in enumerate(ms):
        r = closed_loop_flutter(m.system, [m.actuator], m.C_s, law, M_cb=m.M_cb, q_rtol=Q_RTOL, **flight)
        if r.flutter is not None:
            ref["q_F"][i], ref["omega_F"][i] = r.flutter.q, r.flutter.omega
            ref["mode"][i] = r.flutter.mode if r.flutter.mode is not None else -1
        if r.divergence is not None:
            ref["q_D"][i] = r.divergence.q
    assert np.isfinite(ref["q_F"]).all() and len(set(ref["mode"].tolist())) >= 2, "the sweep switches flutter mode"
    _assert_same(res, ref)
