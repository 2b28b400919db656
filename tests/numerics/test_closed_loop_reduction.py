"""The closed loop without the actuator states its law cannot excite: exact roots, answers and derivatives.

Four surfaces: two identical actuators fed one command (their difference is uncontrollable), a
third of the same dynamics on its own command, a fourth never commanded.  The reduced loop
(:func:`~app.numerics.control.loop._reduce_actuators`) must have every root of the full one
with the left-out roots fixed at actuator poles; searches, sweeps and sensitivities on it must
give the answers of the full loop (a law one ulp off identical rows, which nothing reduces).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from app.numerics.control import (
    Sensor,
    actuator,
    closed_loop_flutter,
    closed_loop_flutter_sweep,
    closed_loop_state_matrix,
    compensator,
    sensor_matrix,
    static_law,
    third_order_actuator,
)
from app.numerics.control.blocks import _law_arrays
from app.numerics.control.closed_loop_sensitivity import closed_loop_perturbation
from app.numerics.control.loop import (
    _affine_terms,
    _aero_parts,
    _closed_matrix,
    _command_groups,
    _reduce_actuators,
    _setup_loop,
)
from app.numerics.stability.path import _flight_coeffs
from app.numerics.statespace import AeroelasticSystem


def _plant(seed=5, feedthrough=False):  # noqa: ANN202
    """Three modes, two lags, four control columns; ``feedthrough``: relative-degree-2 actuators and an
    acceleration sensor (an algebraic loop through ``delta_c``)."""
    rng = np.random.default_rng(seed)
    n, m, n_c = 3, 2, 4
    cols = n + n_c
    X = rng.normal(size=(n, n))
    A2 = 0.05 * rng.normal(size=(n, cols))
    sys_ = AeroelasticSystem(np.eye(n) + 0.1 * X @ X.T, 0.02 * np.diag([1.0, 2.0, 3.0]), np.diag([1.0, 4.0, 9.0]),
                             0.3 * rng.normal(size=(n, cols)), 0.2 * rng.normal(size=(n, cols)), A2,
                             0.3 * rng.normal(size=(n, m)), 0.3 * rng.normal(size=(m, cols)), np.array([-0.2, -0.7]),
                             b=0.5)
    M_cb = 0.05 * rng.normal(size=(n, n_c))
    phi = rng.normal(size=(4, n))
    sensors = [Sensor((1,), kind="velocity"), Sensor((0, 2), (0.5, -0.5))]
    act = third_order_actuator(1000.0, 300.0, 25.0)
    if feedthrough:
        sensors.append(Sensor((3,), kind="acceleration"))
        act = actuator([20.0, 60.0], [1.0, 5.0, 26.0, 30.0])
    K = 0.2 * rng.normal(size=(n_c, len(sensors)))
    K[1] = K[0]
    K[3] = 0.0
    return sys_, M_cb, sensor_matrix(phi, sensors), [act] * n_c, K


def _same_roots(w, ref):  # noqa: ANN001, ANN202
    C = np.abs(w[:, None] - ref[None, :])
    r, c = linear_sum_assignment(C)
    return C[r, c].max() / np.abs(ref).max()


def _one_ulp_off(K):  # noqa: ANN001, ANN202
    """The same law with row 1 one ulp away from row 0 and row 3 a subnormal: nothing is left out."""
    K = K.copy()
    K[1] = np.nextafter(K[0], np.inf)
    K[3] = 5e-324
    return K


@pytest.mark.parametrize("feedthrough", [False, True])
def test_reduced_loop_keeps_every_root_and_fixes_the_left_out_ones(feedthrough):  # noqa: ANN001
    sys_, M_cb, C_s, acts, K = _plant(feedthrough=feedthrough)
    law = compensator([[-3.0]], np.ones((1, C_s.shape[0])), np.array([[0.4], [0.4], [-0.1], [0.0]]), K)
    ctx, law = _setup_loop(sys_, acts, C_s, law, M_cb)
    groups = _command_groups(ctx["acts"], _law_arrays(law))
    assert groups.tolist() == [0, 0, 2, -1]
    red, fixed = _reduce_actuators(ctx, groups)
    assert red["act"][0].shape == (6, 6) and fixed.size == 6
    np.testing.assert_allclose(np.sort_complex(fixed), np.sort_complex(np.tile(acts[0].poles, 2)), rtol=1e-10)
    for rho, q in ((None, np.array([0.0, 0.7, 3.0])), (1.3, np.array([1e-6, 0.7, 3.0]))):
        V = np.full(q.shape, 1.5) if rho is None else np.sqrt(2 * q / rho)
        args = (sys_.GM, sys_.GB, sys_.GK, ctx["Mx"], q, *_flight_coeffs(rho, sys_.b, q, V))
        full = _closed_matrix(_aero_parts(sys_), ctx, _law_arrays(law), *args)
        part = _closed_matrix(_aero_parts(sys_), red, _law_arrays(law), *args)
        assert part.shape[-1] == full.shape[-1] - fixed.size
        for i in range(q.size):
            w = np.concatenate([np.linalg.eigvals(part[i]), fixed])
            assert _same_roots(w, np.linalg.eigvals(full[i])) < 1e-11


def test_command_groups():
    fast, slow = third_order_actuator(1000.0, 300.0, 25.0), third_order_actuator(8.0, 12.0, 6.0)
    acts = [fast, slow, fast, slow, fast]
    K = np.array([[1.0, 2.0], [1.0, 2.0], [1.0, 2.0], [0.0, 0.0], [1.0, 2.5]])
    law = _law_arrays(static_law(K))
    # Same command, different dynamics: a state of its own; a zero row: never commanded.
    assert _command_groups(acts, law).tolist() == [0, 1, 0, -1, 4]
    stacked = tuple(np.stack([x, x]) for x in law)
    stacked[3][1, 2] = 0.0
    assert _command_groups(acts, stacked).tolist() == [[0, 1, 0, -1, 4], [0, 1, -1, -1, 4]]


def test_affine_terms_are_the_matched_assembly():
    sys_, M_cb, C_s, acts, K = _plant()
    ctx, law = _setup_loop(sys_, acts, C_s, static_law(K), M_cb)
    red, _ = _reduce_actuators(ctx, _command_groups(ctx["acts"], _law_arrays(law)))
    rho = 1.3
    c2 = 0.5 * rho * sys_.b ** 2
    T = _affine_terms(_aero_parts(sys_), red, _law_arrays(law), sys_.GM, sys_.GB, sys_.GK, ctx["Mx"], c2)
    q = np.array([0.0, 0.3, 2.0, 7.0])
    c1, _c2, vb = _flight_coeffs(rho, sys_.b, q, np.sqrt(2 * q / rho))
    ref = _closed_matrix(_aero_parts(sys_), red, _law_arrays(law), sys_.GM, sys_.GB, sys_.GK, ctx["Mx"],
                         q, c1, _c2, vb)
    A = T[0] + q[:, None, None] * T[1] + c1[:, None, None] * T[2] + vb[:, None, None] * T[3]
    assert np.abs(A - ref).max() <= 1e-13 * np.abs(ref).max()
    # A feed-through (an algebraic loop through the actuator commands) is not affine.
    sys_, M_cb, C_s, acts, K = _plant(feedthrough=True)
    ctx, law = _setup_loop(sys_, acts, C_s, static_law(K), M_cb)
    assert _affine_terms(_aero_parts(sys_), ctx, _law_arrays(law), sys_.GM, sys_.GB, sys_.GK, ctx["Mx"], c2) is None


@pytest.mark.parametrize("flight", [{"V": 1.5}, {"rho": 1.3, "condition": "matched"}])
@pytest.mark.parametrize("feedthrough", [False, True])
def test_search_answers_equal_those_of_the_full_loop(flight, feedthrough):  # noqa: ANN001
    sys_, M_cb, C_s, acts, K = _plant(feedthrough=feedthrough)
    res = closed_loop_flutter(sys_, acts, C_s, static_law(K), (0.0, 12.0), M_cb=M_cb, q_rtol=1e-11, **flight)
    ref = closed_loop_flutter(sys_, acts, C_s, static_law(_one_ulp_off(K)), (0.0, 12.0), M_cb=M_cb, q_rtol=1e-11,
                              **flight)
    assert len(res.crossings) == len(ref.crossings) >= 1
    for c, r in zip(res.crossings, ref.crossings):
        assert (c.kind, c.direction, c.branch_kind, c.mode) == (r.kind, r.direction, r.branch_kind, r.mode)
        assert c.q == pytest.approx(r.q, rel=1e-9)
        assert c.omega == pytest.approx(r.omega, rel=1e-9, abs=1e-12)
        assert c.slope == pytest.approx(r.slope, rel=1e-6)
    # Every branch is reported, the left-out roots fixed at the actuator poles.
    assert res.root_locus.roots.shape == ref.root_locus.roots.shape
    assert [b.kind for b in res.root_locus.branches] == [b.kind for b in ref.root_locus.branches]


def test_sweep_groups_variations_by_the_states_their_laws_excite():
    sys_, M_cb, C_s, acts, K = _plant()
    s = sys_
    nv = 6
    GK = np.stack([s.GK * (0.9 + 0.05 * i) for i in range(nv)])
    # Alternate laws: one leaves actuators 1 and 3 out, the other only actuator 3.
    other = K.copy()
    other[1] *= 1.3
    laws = [static_law(K if i % 2 == 0 else other) for i in range(nv)]
    head = (s.GM, s.GB)
    tail = (s.A0, s.A1, s.A2, s.D, s.E, s.R, s.b, acts, C_s)
    res = closed_loop_flutter_sweep(*head, GK, *tail, laws, (0.0, 12.0), M_cb=M_cb, rho=1.3, condition="matched",
                                    q_rtol=1e-10, workers=1)
    for i in range(nv):
        one = AeroelasticSystem(s.GM, s.GB, GK[i], s.A0, s.A1, s.A2, s.D, s.E, s.R, b=s.b)
        f = closed_loop_flutter(one, acts, C_s, laws[i], (0.0, 12.0), M_cb=M_cb, rho=1.3, condition="matched",
                                q_rtol=1e-10).flutter
        assert f is not None and res.q_F[i] == pytest.approx(f.q, rel=1e-8)
        assert res.mode[i] == f.mode
    # A variation's answer depends on its own law alone.
    odd = closed_loop_flutter_sweep(*head, GK[1::2], *tail, laws[1::2], (0.0, 12.0), M_cb=M_cb, rho=1.3,
                                    condition="matched", q_rtol=1e-10, workers=1)
    np.testing.assert_array_equal(odd.q_F, res.q_F[1::2])


def test_law_directions_outside_the_reduction_use_the_full_loop():
    sys_, M_cb, C_s, acts, K = _plant()
    res = closed_loop_flutter(sys_, acts, C_s, static_law(K), (0.0, 12.0), M_cb=M_cb, V=1.5, q_rtol=1e-12)
    cs = res.crossings
    lam = [c.eigenvalue.real if c.kind == "divergence" else complex(c.eigenvalue.real, c.omega) for c in cs]
    pert = closed_loop_perturbation(sys_, acts, C_s, static_law(K), [c.q for c in cs], lam, M_cb=M_cb, V=1.5)
    full = pert.unreduced()
    assert pert.x.shape[1] == full.x.shape[1] - 6
    rng = np.random.default_rng(1)
    dGK = rng.normal(size=(2, 3, 3))
    keep = np.zeros((1,) + K.shape)
    keep[0, 0] = keep[0, 1] = rng.normal(size=K.shape[1])  # moves the pair together
    move = rng.normal(size=(1,) + K.shape)  # commands the left-out states too
    z = lambda D: (np.zeros((1, 0, 0)), np.zeros((1, 0, K.shape[1])), np.zeros((1, K.shape[0], 0)), D)  # noqa: E731
    for kw in ({"dGK": dGK}, {"dlaw": z(keep)}, {"dlaw": z(move)}):
        dq, dw = pert.response(**kw)
        dq_f, dw_f = full.response(**kw)
        np.testing.assert_allclose(dq, dq_f, rtol=1e-7, atol=1e-10 * np.abs(dq_f).max())
        np.testing.assert_allclose(dw, dw_f, rtol=1e-7, atol=1e-10 * np.abs(dw_f).max())
