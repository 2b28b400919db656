"""Automatic RFA (app/numerics/rfa_auto.py) on the typical section with Theodorsen aerodynamics.

References are independent of the automatic fit: the p-k method on the
tabulated GAFs (no RFA) and the state-space search on the kept fit, both
called directly here; exact interpolation of polynomials; scaling laws.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.numerics.rfa import fit_minimum_state
from app.numerics.rfa_auto import (
    DesignPoint,
    default_design_flights,
    design_weights,
    fit_auto,
    interpolate_gaf,
    relative_fit_error,
    term_scale_weights,
)
from app.numerics.stability import flutter_search, pk_flutter
from app.numerics.statespace import AeroelasticSystem
from app.numerics.theodorsen import typical_section_gaf, typical_section_model

A_EA = -0.2
K_TAB = np.array([0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2, 1.5])
FLIGHT = dict(condition="matched", rho=1.0, V_range=(0.5, 4.0))


def _points(ratios=(1.0, 0.6, 1.6)):
    """Typical sections whose pitch stiffness is scaled by each ratio (a stiffness variation)."""
    M, K = typical_section_model(A_EA, 0.1, 20.0, 0.24, 0.4)
    out = []
    for r in ratios:
        Kr = K.copy()
        Kr[1, 1] *= r
        out.append(DesignPoint(f"r={r}", {"r": r}, M, 0.01 * np.sqrt(np.diag(np.diag(Kr))), Kr))
    return out


@pytest.fixture(scope="module")
def table():
    return K_TAB, typical_section_gaf(K_TAB, A_EA)


def test_interpolation_is_the_spline_and_exact_for_cubics():
    k = np.linspace(0.0, 1.5, 9)
    Q = ((1 + 2j) + 3 * k - (0.5j) * k**2 + 0.25 * k**3)[:, None, None] * np.ones((1, 2, 3))
    kn = np.array([0.07, 0.71, 1.33])
    exact = ((1 + 2j) + 3 * kn - (0.5j) * kn**2 + 0.25 * kn**3)
    assert np.allclose(interpolate_gaf(k, Q, kn)[:, 1, 2], exact, rtol=1e-12)
    with pytest.raises(ValueError, match="k_new"):
        interpolate_gaf(k, Q, [2.0])


def test_weights_do_not_depend_on_units_or_mode_scaling(table):
    k, Q = table
    pts = _points((1.0,))
    W = design_weights(k, Q, pts, [2.0], [1.5], 1.0)
    # Other force units (GM, GB, GK and q x c; Q = force / q unchanged) and other mode scaling
    # (x -> S x): the weighted relative error of every term is unchanged up to one global factor.
    c, S = 1.0e4, np.diag([3.0, 0.02])
    p = pts[0]
    scaled = [DesignPoint("s", {}, S @ p.GM @ S * c, S @ p.GB @ S * c, S @ p.GK @ S * c)]
    Qs = np.einsum("ab,kbc,cd->kad", S, Q, S)
    Ws = design_weights(k, Qs, scaled, [2.0 * c], [1.5], 1.0)
    ratio = (Ws * np.abs(Qs).max(axis=0)) / (W * np.abs(Q).max(axis=0))
    assert np.allclose(ratio, ratio.flat[0], rtol=1e-8)
    # The normalization weights 1/max(1, |Q|) do not have this property; term-scale weights do.
    assert np.allclose(term_scale_weights(Qs) * np.abs(Qs).max(axis=0), 1.0)


def test_relative_fit_error_ignores_tiny_terms(table):
    k, Q = table
    Qt = Q.copy()
    Qt[:, 1, 0] *= 1e-6  # a negligible term
    fit = fit_minimum_state(k, Qt, None, n_lags=4)
    rel = relative_fit_error(fit, k, Qt)
    # The per-term error of the tiny term is large; the error relative to the size of Q is not,
    # and it equals the Frobenius ratio computed here by hand.
    err = np.linalg.norm((fit.evaluate(k) - Qt).reshape(k.size, -1), axis=1)
    size = np.linalg.norm(Qt.reshape(k.size, -1), axis=1)
    assert np.allclose(rel, err / size)
    assert rel.max() < 0.05 and fit.max_error.max() > 10 * rel.max()
    # In given weights the same ratio is taken in the weighted norm.
    W = term_scale_weights(Qt)
    relw = relative_fit_error(fit, k, Qt, W)
    assert np.allclose(relw, np.linalg.norm((W * (fit.evaluate(k) - Qt)).reshape(k.size, -1), axis=1)
                       / np.linalg.norm((W * Qt).reshape(k.size, -1), axis=1))


def test_auto_fit_agrees_with_p_k_at_every_design_point(table):
    k, Q = table
    pts = _points()
    res = fit_auto(k, Q, pts, 1.0, [FLIGHT])
    cert = res.certificate
    assert res.passed and cert["passed"] and cert["method"] == "minimum_state"
    # Independent check: p-k on the table and the single-case state-space search on the kept fit.
    for p in pts:
        ref = pk_flutter(p.GM, p.GB, p.GK, k, Q, 1.0, **FLIGHT).flutter
        ss = flutter_search(AeroelasticSystem.from_rfa(p.GM, p.GB, p.GK, res.rfa, 1.0, k_range=(0.0, 1.5)),
                            **FLIGHT).flutter
        assert ss.q == pytest.approx(ref.q, rel=cert["tolerance"])
        assert ss.omega == pytest.approx(ref.omega, rel=cert["tolerance"])
    # The constraint frequency is the critical design point's flutter k (between tabulated values).
    crit = min(cert["design_points"], key=lambda d: d["pk"]["dynamic_pressure"])
    assert cert["k_f"] == pytest.approx(crit["pk"]["reduced_frequency"], rel=1e-12)
    assert not np.isclose(K_TAB, cert["k_f"]).any()
    fitted = res.rfa.evaluate(cert["k_f"])
    assert np.allclose(fitted, interpolate_gaf(k, Q, [cert["k_f"]])[0], rtol=1e-9, atol=1e-12)


def test_certificate_is_honest_when_the_tolerance_cannot_be_met(table):
    k, Q = table
    res = fit_auto(k, Q, _points(), 1.0, [FLIGHT], tolerance=1e-9, max_lags=2, max_roger_lags=1)
    cert = res.certificate
    assert not res.passed and cert["passed"] is False
    assert cert["fallback"] == "roger" and [t["method"] for t in cert["tried"]] == ["minimum_state", "roger"]
    assert "misses" in cert["choice"]
    worst = max(max(abs(d["q_difference"]), abs(d["omega_difference"])) for d in cert["design_points"])
    assert worst > 1e-9 and not all(d["passed"] for d in cert["design_points"])


def test_derived_design_flights_are_unit_free():
    GK, Q0 = np.diag([1.0, 4.0]), np.diag([-0.5, 0.1])
    a = default_design_flights(GK, Q0, 1.0, 1.0, 1.5)
    c = 1e3  # force units x c
    b = default_design_flights(c * GK, c * Q0, 1.0, 1.0, 1.5)
    assert [f["V"] for f in a] == [f["V"] for f in b]
    assert [f["q_range"] for f in a] == [f["q_range"] for f in b]
    with pytest.raises(ValueError, match="Q0"):
        default_design_flights(GK, np.zeros((2, 2)), 1.0, 1.0, 1.5)
