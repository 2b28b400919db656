"""Closed-loop crossing sensitivities against central differences of closed-loop flutter solutions.

The plant of :func:`tests.numerics.test_control._plant` has everything switched on (lags, two
surfaces with control mass coupling, displacement, velocity and acceleration sensors, a dynamic
compensator).  Every matrix the loop is built from is moved at once along a random direction
``X(p) = X + p dX``; each crossing's ``dq/dp, d omega/dp`` from the closed-loop eigenvectors
must match the central difference of :func:`~app.numerics.control.closed_loop_flutter` (located
to ``q_rtol = 1e-12``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.numerics.control import closed_loop_flutter, compensator, sensor_matrix, third_order_actuator
from app.numerics.control.closed_loop_sensitivity import closed_loop_flutter_error, closed_loop_perturbation
from app.numerics.sensitivity import rfa_on_axis
from tests.numerics.test_control import _plant


def _moved(seed: int, p: float):  # noqa: ANN202
    sys_, M_cb, phi, sensors, acts, law = _plant(seed)
    rng = np.random.default_rng(100 + seed)
    sym = lambda: (lambda X: X + X.T)(rng.normal(size=(3, 3)))  # noqa: E731
    dGM, dGB, dGK = 0.05 * sym(), 0.01 * sym(), 0.3 * sym()
    dMc = 0.02 * rng.normal(size=M_cb.shape)
    dlaw = tuple(0.1 * rng.normal(size=np.shape(getattr(law, f))) for f in ("A_c", "B_c", "C_c", "D_c"))
    moved_sys = dataclasses.replace(sys_, GM=sys_.GM + p * dGM, GB=sys_.GB + p * dGB, GK=sys_.GK + p * dGK)
    moved_law = compensator(*(getattr(law, f) + p * d for f, d in zip(("A_c", "B_c", "C_c", "D_c"), dlaw)))
    dirs = {"dGM": dGM[None], "dGB": dGB[None], "dGK": dGK[None], "dM_c": dMc[None],
            "dlaw": tuple(d[None] for d in dlaw)}
    return moved_sys, M_cb + p * dMc, sensor_matrix(phi, sensors), acts, moved_law, dirs


@pytest.mark.parametrize("seed, flight", [(4, {"V": 1.0}), (3, {"rho": 1.0, "condition": "matched"})])
def test_closed_loop_sensitivities_match_central_differences(seed, flight):  # noqa: ANN001
    h = 1e-6
    runs = {}
    for p in (0.0, h, -h):
        s, Mc, C_s, acts, law, dirs = _moved(seed, p)
        runs[p] = closed_loop_flutter(s, acts, C_s, law, (0.0, 20.0), M_cb=Mc, q_rtol=1e-12, **flight)
    s, Mc, C_s, acts, law, dirs = _moved(seed, 0.0)
    cs = runs[0.0].crossings
    assert len(cs) >= 4 and all(len(runs[p].crossings) == len(cs) for p in (h, -h))
    lam = [c.eigenvalue.real if c.kind == "divergence" else complex(c.eigenvalue.real, c.omega) for c in cs]
    kw = {"rho": flight["rho"]} if "rho" in flight else {"V": flight["V"]}
    pert = closed_loop_perturbation(s, acts, C_s, law, [c.q for c in cs], lam, M_cb=Mc, **kw)
    dq, dw = pert.response(**dirs)
    kinds = set()
    for i, c in enumerate(cs):
        cp, cm = runs[h].crossings[i], runs[-h].crossings[i]
        assert cp.kind == cm.kind == c.kind
        fd_q, fd_w = (cp.q - cm.q) / (2 * h), (cp.omega - cm.omega) / (2 * h)
        assert dq[i, 0] == pytest.approx(fd_q, rel=1e-4, abs=1e-6 * c.q), (i, c.kind)
        if c.kind == "flutter":
            assert dw[i, 0] == pytest.approx(fd_w, rel=1e-4, abs=1e-6 * c.omega), i
        else:
            assert dw[i, 0] == 0.0
        kinds.add(c.kind)
        assert abs(fd_q) > 1e-3 * c.q  # a sensitivity worth checking
    assert kinds == ({"flutter", "divergence"} if seed == 4 else {"flutter"})


def _no_feed_through(acts):  # noqa: ANN001, ANN202
    """The plant's actuators with the second (relative degree 2: a feed-through into ``delta''``, which
    the control mass coupling uses) replaced by a third-order one."""
    return [acts[0], third_order_actuator(800.0, 200.0, 20.0)]


@pytest.mark.parametrize("flight", [{"V": 1.0}, {"rho": 1.0, "condition": "matched"}])
def test_closed_loop_aero_estimate_is_the_shift_to_the_true_aerodynamics(flight):  # noqa: ANN001
    # The "table" is the fit with its A0 moved on the structural rows: the aerodynamic part of the
    # estimate must be the actual move of every crossing, which the closed-loop search on the moved
    # fit gives independently (matched flight: the Newton steps take the exact A0 shift on the
    # affine terms, non-matched the full assembly).
    s, Mc, C_s, acts, law, _dirs = _moved(4, 0.0)
    if "rho" in flight:
        acts = _no_feed_through(acts)
    n, c = s.n, s.n + len(acts)
    dA0 = 0.01 * np.random.default_rng(7).normal(size=(n, c))
    moved = dataclasses.replace(s, A0=np.concatenate([s.A0[:, :c] + dA0, s.A0[:, c:]], axis=1))
    res = closed_loop_flutter(s, acts, C_s, law, (0.0, 20.0), M_cb=Mc, q_rtol=1e-12, **flight)
    ref = closed_loop_flutter(moved, acts, C_s, law, (0.0, 20.0), M_cb=Mc, q_rtol=1e-12, **flight)
    cs = res.crossings
    assert len(ref.crossings) == len(cs)
    lam = [x.eigenvalue.real if x.kind == "divergence" else complex(x.eigenvalue.real, x.omega) for x in cs]
    kw = {"rho": flight["rho"]} if "rho" in flight else {"V": flight["V"]}
    pert = closed_loop_perturbation(s, acts, C_s, law, [x.q for x in cs], lam, M_cb=Mc, **kw)
    assert (pert.assembly.terms is not None) == ("rho" in flight)
    fit = rfa_on_axis(s, n, c)
    table = lambda k: tuple(a + b for a, b in zip(fit(k), (dA0, 0.0)))  # noqa: E731
    est = closed_loop_flutter_error(pert, dGK_structural=np.zeros((n, n)), aero_fit=fit, aero_table=table)
    assert np.all(est["structural"] == 0.0)
    moved_enough = 0
    for i, (x, r) in enumerate(zip(cs, ref.crossings)):
        actual = x.q / r.q - 1
        # The Newton steps stop at about two digits of the move (as the open-loop estimate's).
        assert est["aerodynamic"][i] == pytest.approx(actual, rel=1e-2, abs=1e-7), i
        moved_enough += abs(actual) > 1e-3
    assert moved_enough >= 2


@pytest.mark.parametrize("seed", [3, 4])
@pytest.mark.parametrize("c_extra", [0, 1, 2])
def test_matched_assembly_from_affine_terms_and_the_a0_shift_is_the_full_assembly(seed, c_extra):  # noqa: ANN001
    # Matched flight without actuator feed-through: A_cl, dA_cl/dq and A_cl with A0 moved come from
    # the affine terms and the exact A0 shift; they must equal the full assembly to round-off, with
    # acceleration sensors and a dynamic compensator (the paths the shift reaches the feedback by).
    from app.numerics.control.closed_loop_sensitivity import _CS
    from app.numerics.control.loop import _aero_parts, _closed_matrix
    from app.numerics.stability.path import _dcoeffs, _flight_coeffs

    s, Mc, C_s, acts, law, _dirs = _moved(seed, 0.0)
    acts = _no_feed_through(acts)
    asm = closed_loop_perturbation(s, acts, C_s, law, [2.0], [1j], M_cb=Mc, rho=1.3).assembly
    assert asm.terms is not None
    q = np.array([0.7, 3.1, 12.0])
    rng = np.random.default_rng(seed)
    dQ = 0.05 * (rng.normal(size=(3, s.n, s.n + c_extra)) + 1j * rng.normal(size=(3, s.n, s.n + c_extra)))
    A0 = np.array(np.broadcast_to(s.A0, (3,) + s.A0.shape), dtype=complex)
    A0[:, :, :s.n + c_extra] += dQ
    full = asm.matrix(q, A0=A0)  # an A0 given: the full assembly
    fast = asm.with_mismatch(q, dQ)
    scale = np.abs(full).max()
    assert np.abs(fast - full).max() <= 1e-12 * scale
    # Without a mismatch, from the terms against the assembly; dA/dq against a complex step.
    V = asm.V(q)
    c1, c2, vb = _flight_coeffs(asm.rho, s.b, q, V)
    direct = _closed_matrix(_aero_parts(s), asm.ctx, asm.law, s.GM, s.GB, s.GK, asm.ctx["Mx"], q, c1, c2, vb)
    assert np.abs(asm.matrix(q) - direct).max() <= 1e-12 * scale
    h = _CS * q
    d1, d2, dv = _dcoeffs(asm.rho, s.b, V)
    Z = _closed_matrix(_aero_parts(s), asm.ctx, asm.law, s.GM, s.GB, s.GK, asm.ctx["Mx"], q + 1j * h,
                       c1 + 1j * h * d1, c2 + 1j * h * d2, vb + 1j * h * dv)
    dA = Z.imag / h[:, None, None]
    assert np.abs(asm.d_q(q) - dA).max() <= 1e-10 * np.abs(dA).max()


@pytest.mark.parametrize("seed, flight", [(4, {"V": 1.0}), (3, {"rho": 1.0, "condition": "matched"})])
def test_stacked_directions_give_each_directions_response(seed, flight):  # noqa: ANN001
    """Directions evaluated in one complex-step assembly (the service's design sensitivities plus the
    structural residual) give what each gives alone, to 1e-9 relative, and the error estimate from
    that response is the estimate's own."""
    s, Mc, C_s, acts, law, dirs = _moved(seed, 0.0)
    res = closed_loop_flutter(s, acts, C_s, law, (0.0, 20.0), M_cb=Mc, **flight)
    cs = res.crossings
    lam = [c.eigenvalue.real if c.kind == "divergence" else complex(c.eigenvalue.real, c.omega) for c in cs]
    kw = {"rho": flight["rho"]} if "rho" in flight else {"V": flight["V"]}
    pert = closed_loop_perturbation(s, acts, C_s, law, [c.q for c in cs], lam, M_cb=Mc, **kw)
    dGK_err = 1e-3 * np.diag([1.0, -2.0, 0.5]) @ s.GK        # a residual of another size than the designs
    zero = lambda d: np.concatenate([d, np.zeros_like(d)])     # noqa: E731
    stacked = pert.response(dGM=zero(dirs["dGM"]), dGB=zero(dirs["dGB"]),
                            dGK=np.concatenate([dirs["dGK"], dGK_err[None]]),
                            dM_c=zero(dirs["dM_c"]), dlaw=tuple(zero(d) for d in dirs["dlaw"]))
    alone = pert.response(**dirs), pert.response(dGK=dGK_err[None])
    for k in range(2):
        np.testing.assert_allclose(stacked[k][:, :1], alone[0][k], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(stacked[k][:, 1:], alone[1][k], rtol=1e-9, atol=1e-12)
    assert np.all(np.abs(alone[1][0]) > 0)
    own = closed_loop_flutter_error(pert, dGK_structural=dGK_err)
    given = closed_loop_flutter_error(pert, dGK_structural=dGK_err,
                                      structural_response=(stacked[0][:, 1], stacked[1][:, 1]))
    for key in ("structural", "q"):
        np.testing.assert_allclose(given[key], own[key], rtol=1e-9)
