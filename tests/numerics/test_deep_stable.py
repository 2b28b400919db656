"""Steps settled as far-stable in a crossing search: the crossings, their branches and the guard.

A crossing search (:func:`~app.numerics.stability.flutter_search`, the closed loop's too) settles
a step whose doubt lies only among roots far in the stable half-plane without splitting it
(:func:`~app.numerics.stability.matching._deep_stable`); where a branch so left uncertain reaches
the axis, the locus is tracked again with every step resolved.  The references are the exact
tracking of the same case (``exact_branches=True``, every step resolved as in a drawn locus) and,
for the guard, a locus of non-interacting 2 x 2 blocks whose roots are known in closed form.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from app.numerics.stability import matching, tracking
from app.numerics.stability.path import _FlightPath
from app.numerics.stability.results import BranchInfo


def test_deep_stable_settles_only_doubt_left_of_its_displacement():
    """Two roots whose predictions are no better than their distance: settled at -50 with the optimal
    assignment, the sharp root untouched; the same doubt next to the axis (-0.5) is left to the
    splitting, and so is a step whose other doubt is not far-stable."""
    for shift, expect in ((-50.0, True), (-0.5, False)):
        wa = np.array([shift + 10j, shift + 11j, -3.0 + 40j])
        wb = np.array([shift + 11.2j, shift + 10.1j, -3.0 + 41j])
        pred = np.array([shift + 10.7j, shift + 10.6j, -3.0 + 41j])
        p = np.abs(pred[:, None] - wb[None, :]).argmin(axis=1)
        r = np.array([0.9, 0.9, 0.0])
        st = np.array([2.0, 2.0, 0.0])
        ok, newp, doubt = matching._deep_stable(wa[None], wb[None], pred[None], p[None], np.zeros(1, bool),
                                                r[None], st[None])
        assert bool(ok[0]) is expect
        if expect:
            np.testing.assert_array_equal(newp[0], [0, 1, 2])
            assert doubt[0, 0] == doubt[0, 1] > 0 and doubt[0, 2] == 0
    # A second, independent doubt next to the axis keeps the step unclear.
    wa = np.array([-50 + 10j, -50 + 11j, -0.5 + 40j, -0.5 + 41j])
    wb = np.array([-50 + 11.2j, -50 + 10.1j, -0.5 + 41.2j, -0.5 + 40.1j])
    pred = np.array([-50 + 10.7j, -50 + 10.6j, -0.5 + 40.7j, -0.5 + 40.6j])
    p = np.abs(pred[:, None] - wb[None, :]).argmin(axis=1)
    ok, _newp, _doubt = matching._deep_stable(wa[None], wb[None], pred[None], p[None], np.zeros(1, bool),
                                              np.full((1, 4), 0.9), np.full((1, 4), 2.0))
    assert not ok[0]


def test_a_crowd_moving_together_is_settled_by_its_prediction_error():
    """Near-repeated real roots growing like V (Roger's lag roots off a tiny q): they move by 27 per
    step, far more than their distance to the axis, but their predictions miss by 0.3 or less, so
    the group is settled; with one root of the crowd at -0.5 it is not."""
    for last, expect in ((-30.3, True), (-0.5, False)):
        wa = np.array([-3.333, -3.3331, -2.0 + 40j])
        pred = np.array([-30.59, -30.589, -18.0 + 41j])
        wb = np.array([-30.589, last, -18.0 + 41j])
        p = np.array([0, 1, 2])
        ok, newp, _doubt = matching._deep_stable(wa[None], wb[None], pred[None], p[None], np.zeros(1, bool),
                                                 np.array([[0.9, 0.9, 0.0]]), np.array([[1e5, 1e5, 0.0]]))
        assert bool(ok[0]) is expect
        if expect:
            np.testing.assert_array_equal(newp[0], [0, 1, 2])


@dataclass
class _Veering(_FlightPath):
    """Eq. 14 stand-in, affine in ``s = q``: roots 1 and 2 veer (coupling ``eps``) near ``-55 + 40i`` while
    root 3 passes the same place, a bystander pair sits at ``-5 - 2s + 90i``; conjugates complete the set.

    Along their own diagonal lines root 1 (``-80 + 100 s + 40i``) would cross the axis at
    ``s = 0.8`` and root 2 stay put, but at the veering (``s = 0.25``) the two exchange lines, so
    the branch named 2 at ``q = 0`` is the one that crosses.  The veering happens far in the
    stable half-plane and next to root 3, where a straight prediction across a coarse step picks
    root 1's line for branch 1.
    """

    V_fixed: float | None = 1.0
    rho: float | None = None
    eps: float = 1.5

    @property
    def system(self):  # noqa: ANN201
        return type("S", (), {"b": 1.0, "R": np.zeros(0)})()

    def matrices(self, q):
        s = np.asarray(q, dtype=float)[..., None, None]
        c, z = -55.0 + 40j, 0.0 * s
        l1 = -80.0 + 100.0 * s + 40j
        l2 = c + (-10.0 - 40j) * (s - 0.25)
        l3 = c + (20.0 + 60j) * (s - 0.27)
        return np.block([[l1, self.eps + z, z], [self.eps + z, l2, z], [z, z, l3]])

    def eigvals(self, q):
        w = np.linalg.eigvals(self.matrices(q))
        by = (-5.0 - 2.0 * np.asarray(q, dtype=float) + 90j)[..., None]
        return np.concatenate([w, w.conj(), by, by.conj()], axis=-1)

    def identify(self, q_ref, w):
        ref = np.concatenate([np.diagonal(self.matrices(np.array([q_ref]))[0]), [-5.0 + 90j]])
        ref = np.concatenate([ref, ref.conj()])
        col = np.array([np.abs(w - x).argmin() for x in ref])
        infos = [BranchInfo(j, "structural", j % 4 + 1, None, complex(w[col[j]]), abs(ref[j]), j < 4)
                 for j in range(8)]
        return infos, col, None


def _spy_track(monkeypatch):
    """Record every tracking :func:`~app.numerics.stability.tracking._locus` runs: its ``exact`` flag, or
    "named" for the guard's tracking that settles far-stable doubt only among branches of one name."""
    calls = []
    real_track = tracking._track

    def spy(*a, **k):
        names = a[6] if len(a) > 6 else k.get("names")
        calls.append("named" if names is not None else (a[5] if len(a) > 5 else k.get("exact", True)))
        return real_track(*a, **k)

    monkeypatch.setattr(tracking, "_track", spy)
    return calls, real_track


def _crossing_modes(locus):
    return [br.mode for j, br in enumerate(locus.branches) if br.upper and np.any(locus.roots[:, j].real > 0)]


def test_guard_retracks_a_branch_left_uncertain_that_reaches_the_axis(monkeypatch):
    """The far-stable settling gives the veering's crossing line to branch 1; the guard tracks
    again, settling such doubt only among branches of one name (the veering's are of three
    modes, so it splits them), and names branch 2, as a 401-point exact tracking does.  With the
    guard off the crossing is given to the wrong branch, so the guard is what keeps the name."""
    sweep = _Veering()
    fine = tracking._locus(sweep, 0.0, 1.0, 401, 4000, exact=True)[0]
    assert _crossing_modes(fine) == [2]
    calls, real_track = _spy_track(monkeypatch)
    relaxed = tracking._locus(sweep, 0.0, 1.0, 13, 500, exact=False)[0]
    assert calls == [False, "named"]
    assert _crossing_modes(relaxed) == [2]
    assert relaxed.unresolved_steps == 0

    def no_guard(*a, **k):
        out = real_track(*a, **k)
        return out[:4] + (np.zeros_like(out[4]),)

    monkeypatch.setattr(tracking, "_track", no_guard)
    fooled = tracking._locus(sweep, 0.0, 1.0, 13, 500, exact=False)[0]
    assert _crossing_modes(fooled) == [1]
    assert fooled.q.size < relaxed.q.size


@pytest.fixture(scope="module")
def flap_wing():  # noqa: ANN201
    """The flap wing's closed loop (tip pitch-rate feedback) with a 6-lag Minimum-State fit."""
    import dataclasses

    from app.examples.wing import make_wing_store
    from app.examples.wing_control import fm_closed_loop_model
    from app.numerics.rfa import fit_minimum_state

    wing = make_wing_store()
    fm = fm_closed_loop_model(wing)
    return wing, fm, dataclasses.replace(fm, rfa=fit_minimum_state(fm.k, fm.Q_b, n_lags=6))


def _closed_loop(m, gain, **kw):
    from app.examples.wing_control import pitch_rate_law
    from app.numerics.control import closed_loop_flutter

    return closed_loop_flutter(m.system, [m.actuator], m.C_s, pitch_rate_law(gain), V_range=(1.0, 110.0),
                               condition="matched", rho=1.225, M_cb=m.M_cb, q_rtol=1e-8, **kw)


@pytest.mark.parametrize("factor, gain", [(0.3, 0.0), (0.3, 0.05), (1.0, 0.02), (3.0, 0.05), (10.0, 0.02)])
def test_closed_loop_search_settles_far_stable_doubt_with_the_same_crossings(monkeypatch, flap_wing, factor, gain):
    """The crossing search against the exact tracking of the same case: the same crossings, of the
    same branches, within 2 q_rtol (q and frequency), and over the five cases fewer points."""
    wing, _roger, fm = flap_wing
    m = fm.model(wing.k_theta * factor)
    calls, _ = _spy_track(monkeypatch)
    fast = _closed_loop(m, gain)
    ref = _closed_loop(m, gain, exact_branches=True)
    assert calls[0] is False and calls[-1] is True
    got = fast.crossings + fast.spurious
    want = ref.crossings + ref.spurious
    assert want
    assert [(c.kind, c.direction, c.branch_kind, c.mode, c.branch_omega0) for c in got] == \
        [(c.kind, c.direction, c.branch_kind, c.mode, c.branch_omega0) for c in want]
    for c, r in zip(got, want):
        assert c.q == pytest.approx(r.q, rel=2e-8)
        assert c.omega == pytest.approx(r.omega, rel=2e-8, abs=1e-9 * max(r.omega, 1.0))
    _POINTS.append((fast.root_locus.q.size, ref.root_locus.q.size))


_POINTS: list = []


def test_closed_loop_search_tracks_fewer_points(flap_wing):
    """Over the cases above (run first) the search tracks fewer points than the exact tracking."""
    if len(_POINTS) < 5:
        wing, _roger, fm = flap_wing
        for factor, gain in [(0.3, 0.0), (0.3, 0.05), (1.0, 0.02), (3.0, 0.05), (10.0, 0.02)]:
            m = fm.model(wing.k_theta * factor)
            _POINTS.append((_closed_loop(m, gain).root_locus.q.size,
                            _closed_loop(m, gain, exact_branches=True).root_locus.q.size))
    fast, exact = np.sum(_POINTS, axis=0)
    assert fast < exact


def test_roger_crowd_is_settled_with_the_same_crossings(flap_wing):
    """Roger's fit (each lag root once per mode, 101 states): the near-repeated lag roots crowd at
    every step, and the exact tracking splits them to its grid cap.  The search finds the same
    crossings, of the same kinds and branches (a divergence's lag root of origin aside), within
    2 q_rtol, on a fraction of the points."""
    wing, roger, _fm = flap_wing
    fast_pts = exact_pts = 0
    for factor in (0.3, 1.0, 10.0):
        m = roger.model(wing.k_theta * factor)
        fast = _closed_loop(m, 0.02)
        ref = _closed_loop(m, 0.02, exact_branches=True)
        got, want = fast.crossings + fast.spurious, ref.crossings + ref.spurious
        assert want
        assert [(c.kind, c.direction, c.branch_kind, c.mode) for c in got] == \
            [(c.kind, c.direction, c.branch_kind, c.mode) for c in want]
        for c, r in zip(got, want):
            assert c.q == pytest.approx(r.q, rel=2e-8)
            assert c.omega == pytest.approx(r.omega, rel=2e-8, abs=1e-9 * max(r.omega, 1.0))
            if not (c.kind == "divergence" and c.branch_kind == "lag"):
                assert c.branch_omega0 == r.branch_omega0
        fast_pts += fast.root_locus.q.size
        exact_pts += ref.root_locus.q.size
    assert fast_pts < 0.5 * exact_pts


def test_components_are_scipys_connected_components():
    """The small-graph labelling of the settled groups against scipy.sparse.csgraph (random graphs)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(2, 150))
        k = int(rng.integers(1, 2 * n))
        src, dst = rng.integers(0, n, k), rng.integers(0, n, k)
        got = matching._components(src, dst, n)
        ref = connected_components(coo_matrix((np.ones(k), (src, dst)), shape=(n, n)), directed=False)[1]
        assert np.unique(got).size == np.unique(ref).size
        assert all(np.unique(ref[got == g]).size == 1 for g in np.unique(got))
        assert np.all(got <= np.arange(n))


def test_doubt_among_roots_coincident_at_the_start_is_settled_in_every_tracking():
    """Roger's lag roots of one value leave s = -0.3 together and fan out into pairs near -88 (the
    first step of the doublet-lattice example's matched locus, V = 0.02 -> 5.9): their predictions
    miss by far more than their spread, and they start next to the axis, so they are not far-stable.
    They coincide at the start, so every assignment gives the same crossings: the group is settled by
    its optimal assignment in the crossing search and in the exact tracking (``far=False``), with no
    group labelled uncertain.  Apart by 1e-3 at the start, the same doubt is left to the splitting."""
    pair = np.array([-88.24 - 0.41j, -88.24 + 0.41j, -88.44 + 0.07j, -88.44 - 0.07j])
    wb = np.concatenate([pair, [-0.2 + 20.1j]])
    pred = np.array([-88.486] * 4 + [-0.2 + 20.1j])
    p = np.arange(5)
    r = np.array([[2447.0, 2447.0, 437.5, 437.5, 0.0]])
    st = np.array([[1.8e5, 1.8e5, 1.8e5, 1.8e5, 0.0]])
    for spread, expect in ((1e-12, True), (1e-3, False)):
        wa = np.concatenate([-0.3 + spread * np.arange(4), [-0.2 + 20j]])
        for far in (True, False):
            ok, newp, doubt = matching._deep_stable(wa[None], wb[None], pred[None], p[None], np.zeros(1, bool),
                                                    r, st, far=far)
            assert bool(ok[0]) is expect, (spread, far)
            if expect:
                assert sorted(newp[0]) == [0, 1, 2, 3, 4] and newp[0, 4] == 4
                assert not doubt.any()


def _dlm_roger():  # noqa: ANN202
    """The doublet-lattice example (14 modes, automatic fit: Roger, 6 lag roots once per mode, 112 states)
    at k_theta = 100 N*m/rad, as the service assembles it (tests/data/dlm_roger_system.npz, SI units)."""
    from app.numerics.statespace import AeroelasticSystem

    z = np.load(Path(__file__).parents[1] / "data" / "dlm_roger_system.npz", allow_pickle=False)
    return AeroelasticSystem(*(z[k] for k in ("GM", "GB", "GK", "A0", "A1", "A2", "D", "E", "R")), b=float(z["b"]),
                             k_range=tuple(z["k_range"]))


def test_roger_lag_roots_leaving_zero_together_cost_no_refinement_below_the_range():
    """Matched flight from V = 20 m/s: the locus is tracked from V = 0.02 (where the branches are
    named), across which the six Roger lag values leave s = 0 as six crowds of 14 coincident roots.
    Settling the crowds saves the splitting that chased them towards V = 0: the drawn locus (every
    step resolved) places at most 40 of its points below 20 m/s (26 of 137; 176 of 287 when it split
    them, with 4 steps left unresolved), the crossing search at most 20 (2 of 96; 156 of 270), and
    neither leaves a step unresolved.  The crossings are checked against direct eigenvalues
    without tracking: the number of roots in the right half-plane at 361 speeds (away from the
    crossings by 0.05 m/s) equals the count the crossings imply (2 per flutter pair, 1 per divergence)."""
    from app.numerics.stability import flutter_search, root_locus
    from app.numerics.stability.stacks import _sweep_from_args

    system = _dlm_roger()
    kw = {"V_range": (20.0, 200.0), "condition": "matched", "rho": 1.225}
    locus = root_locus(system, **kw)
    V = np.broadcast_to(locus.V, locus.q.shape)
    assert int(np.count_nonzero(V < 20.0)) <= 40
    assert locus.unresolved_steps == 0
    res = flutter_search(system, **kw)
    V = np.broadcast_to(res.root_locus.V, res.root_locus.q.shape)
    assert int(np.count_nonzero(V < 20.0)) <= 20
    assert res.root_locus.unresolved_steps == 0
    events = sorted(res.crossings + res.spurious, key=lambda c: c.V)
    assert [c.kind for c in events if c.direction == "destabilizing"][:2] == ["flutter", "divergence"]
    sweep = _sweep_from_args(system, "matched", None, 1.225)
    Vs = np.linspace(20.0, 200.0, 361)
    Vs = Vs[np.min(np.abs(Vs[:, None] - np.array([c.V for c in events])[None, :]), axis=1) > 0.05]
    n_rhp = np.count_nonzero(sweep.eigvals(0.5 * 1.225 * Vs ** 2).real > 0.0, axis=1)
    start = sum(2 if abs(r.eigenvalue.imag) > 0 else 1 for r in res.unstable_at_start)
    implied = np.full(Vs.size, start)
    for c in events:
        implied += np.where(Vs > c.V, (2 if c.kind == "flutter" else 1) * (1 if c.direction == "destabilizing" else -1), 0)
    np.testing.assert_array_equal(n_rhp, implied)


@pytest.mark.parametrize("kw", [{"V_range": (20.0, 200.0), "condition": "matched", "rho": 1.225},
                                {"q_range": (0.0, 20000.0), "condition": "nonmatched", "V": 100.0}])
def test_a_locus_without_its_lag_branches_tracks_the_structural_ones_identically_on_fewer_points(kw):
    """``resolve_lags=False`` (the service's locus when lag branches are not shown) settles doubt among
    far-stable branches of one name (Roger's repeated lag roots) without splitting: on the Roger
    example every structural branch equals the fully resolved locus's at every point the two share
    (rel 1e-10), both hold the divergence's real root through s = 0, and the grid is at most 0.85 of
    the full one's size (90 of 137 points matched, 60 of 73 non-matched)."""
    from app.numerics.stability import flutter_search, root_locus

    system = _dlm_roger()
    full = root_locus(system, **kw)
    lean = root_locus(system, resolve_lags=False, **kw)
    assert lean.unresolved_steps == 0 and lean.q.size <= 0.85 * full.q.size
    _common, i_f, i_l = np.intersect1d(full.q, lean.q, return_indices=True)
    assert i_l.size == lean.q.size
    for j, br in enumerate(full.branches):
        assert lean.branches[j] == br
        if br.kind == "structural":
            np.testing.assert_allclose(lean.roots[i_l, j], full.roots[i_f, j], rtol=1e-10,
                                       atol=1e-10 * np.abs(full.roots).max())
    (q_D,) = [c.q for c in flutter_search(system, **kw).crossings if c.kind == "divergence"]
    assert full.diverging_at(q_D) is not None and lean.diverging_at(q_D) is not None
