"""Eq. 14 assembly checked against the Eq. 13 transfer function and closed forms."""

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from app.numerics.statespace import (
    AeroelasticSystem,
    FlightConditions,
    aeroelastic_state_matrix,
    input_matrices,
    output_matrices,
    structural_roots,
)


def _random_model(n=4, m=3, n_u=2, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, n))
    GM = np.eye(n) + 0.1 * (X @ X.T)
    GK = np.diag(np.linspace(1.0, 9.0, n) ** 2)
    GB = 0.02 * np.diag(np.linspace(1.0, 9.0, n))
    nc = n + n_u
    A0 = 0.3 * rng.standard_normal((n, nc))
    A1 = 0.3 * rng.standard_normal((n, nc))
    A2 = 0.05 * rng.standard_normal((n, nc))
    D = rng.standard_normal((n, m))
    E = rng.standard_normal((m, nc))
    R = -np.linspace(0.2, 1.5, m)
    return GM, GB, GK, A0, A1, A2, D, E, R


def _match_max_error(a, b):
    """Largest |a_i - b_p(i)| relative to |b| after optimal pairing."""
    C = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(C)
    return float(np.max(C[r, c] / np.maximum(np.abs(b[c]), 1.0)))


def _Q_tilde(A0, A1, A2, D, E, R, sbar):
    """Eq. 13 evaluated directly."""
    return A0 + A1 * sbar + A2 * sbar**2 + D @ np.diag(1.0 / (sbar - R)) @ E * sbar


def test_q0_eigenvalues_are_structural_and_lag_roots():
    GM, GB, GK, A0, A1, A2, D, E, R = _random_model()
    V, b = 3.0, 0.7
    A = aeroelastic_state_matrix(GM, GB, GK, A0, A1, A2, D, E, R, 0.0, V, b)
    lam = np.linalg.eigvals(A)
    n = GM.shape[0]
    # Independent reference: generalized linearization of s^2 GM + s GB + GK.
    L0 = np.block([[np.zeros((n, n)), np.eye(n)], [-GK, -GB]])
    L1 = np.block([[np.eye(n), np.zeros((n, n))], [np.zeros((n, n)), GM]])
    s_struct = scipy.linalg.eigvals(L0, L1)
    expected = np.concatenate([s_struct, (V / b) * R])
    # Round-off level agreement (1e-10 relative).
    assert _match_max_error(lam, expected) < 1e-10
    assert _match_max_error(structural_roots(GM, GB, GK), s_struct) < 1e-10


def test_eigenvalues_solve_the_eq13_characteristic_equation():
    GM, GB, GK, A0, A1, A2, D, E, R = _random_model(seed=3)
    n = GM.shape[0]
    V, b, q = 2.0, 0.5, 1.7
    A = aeroelastic_state_matrix(GM, GB, GK, A0, A1, A2, D, E, R, q, V, b)
    lam = np.linalg.eigvals(A)
    assert lam.size == 2 * n + R.size
    for s in lam:
        L = s**2 * GM + s * GB + GK + q * _Q_tilde(A0[:, :n], A1[:, :n], A2[:, :n], D, E[:, :n], R, s * b / V)
        sv = np.linalg.svd(L, compute_uv=False)
        # det(L(s)) = 0: the smallest singular value vanishes to round-off (1e-9 of the largest).
        assert sv[-1] < 1e-9 * sv[0]


def test_one_dof_with_one_lag_closed_form():
    m_, c_, k_ = 2.0, 0.3, 50.0
    a0, a1, a2, d, e, r = -4.0, 1.5, 0.2, 0.8, 1.3, -0.4
    q, V, b = 3.0, 10.0, 0.5
    A = aeroelastic_state_matrix([[m_]], [[c_]], [[k_]], [[a0]], [[a1]], [[a2]], [[d]], [[e]], [r], q, V, b)
    Mb, Bb, Kb = m_ + q * b * b / V**2 * a2, c_ + q * b / V * a1, k_ + q * a0
    p = r * V / b
    # (Mb s^2 + Bb s + Kb)(s - p) + q d e s = 0
    coeffs = [Mb, Bb - Mb * p, Kb - Bb * p + q * d * e, -Kb * p]
    assert _match_max_error(np.linalg.eigvals(A), np.roots(coeffs)) < 1e-12


def test_batched_call_equals_per_case_calls():
    GM, GB, GK, A0, A1, A2, D, E, R = _random_model(seed=5)
    rng = np.random.default_rng(7)
    n = GM.shape[0]
    dK = np.stack([np.zeros((n, n))] + [np.diag(rng.uniform(-0.5, 2.0, n)) for _ in range(2)])
    GKb = GK + dK  # three structural variations (Eq. 17)
    GMb = np.stack([GM, GM * 1.1, GM])
    qs = np.array([0.0, 0.3, 1.1, 2.5, 4.0])
    V, b = 1.5, 0.8
    A = aeroelastic_state_matrix(GMb, GB, GKb, A0, A1, A2, D, E, R, qs, V, b)
    assert A.shape == (3, qs.size, 2 * n + R.size, 2 * n + R.size)
    for i in range(3):
        for j, q in enumerate(qs):
            Aij = aeroelastic_state_matrix(GMb[i], GB, GKb[i], A0, A1, A2, D, E, R, q, V, b)
            np.testing.assert_allclose(A[i, j], Aij, rtol=1e-13, atol=1e-13)


def test_matched_conditions_and_system_container():
    GM, GB, GK, A0, A1, A2, D, E, R = _random_model(seed=2)
    rho, b = 1.2, 0.6
    fc = FlightConditions.matched_from_V([1.0, 2.0, 4.0], rho)
    np.testing.assert_allclose(fc.q, 0.5 * rho * np.array([1.0, 4.0, 16.0]))
    np.testing.assert_allclose(FlightConditions.matched_from_q(fc.q, rho).V, fc.V)
    sys_ = AeroelasticSystem(GM, GB, GK, A0, A1, A2, D, E, R, b=b)
    A = sys_.state_matrices(fc)
    A_ref = aeroelastic_state_matrix(GM, GB, GK, A0, A1, A2, D, E, R, fc.q, fc.V, b)
    np.testing.assert_allclose(A, A_ref, rtol=1e-13, atol=1e-13)
    nm = FlightConditions.nonmatched([0.0, 1.0], 3.0)
    assert not nm.matched and fc.matched
    np.testing.assert_allclose(nm.V, [3.0, 3.0])


def test_input_and_output_matrices_reproduce_the_frequency_response():
    GM, GB, GK, A0, A1, A2, D, E, R = _random_model(seed=11)
    n, n_u = GM.shape[0], A0.shape[1] - GM.shape[0]
    q, V, b = 1.3, 2.5, 0.4
    Mc = 0.1 * np.arange(n * n_u, dtype=float).reshape(n, n_u)
    A = aeroelastic_state_matrix(GM, GB, GK, A0, A1, A2, D, E, R, q, V, b)
    B = input_matrices(GM, A0, A1, A2, D, E, R, q, V, b, M_c=Mc)
    phi_s = np.array([[1.0, 0.5, -0.2, 0.3]])
    C, Dy = output_matrices(phi_s, A, B, kind="acceleration")
    for s in (0.7j, 3.1j, -0.2 + 1.5j):
        u = np.array([1.0, -0.4])
        U = np.concatenate([u, s * u, s * s * u])
        X = np.linalg.solve(s * np.eye(A.shape[0]) - A, B @ U)
        # Direct frequency-domain solution of the Eq. 13/14 forced equation.
        Qs = _Q_tilde(A0, A1, A2, D, E, R, s * b / V)
        L = s**2 * GM + s * GB + GK + q * Qs[:, :n]
        xi = -np.linalg.solve(L, (q * Qs[:, n:] + s * s * Mc) @ u)
        np.testing.assert_allclose(X[:n], xi, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(C @ X + Dy @ U, phi_s @ (s * s * xi), rtol=1e-9, atol=1e-12)
    Cd, _ = output_matrices(phi_s, A, kind="displacement")
    Cv, _ = output_matrices(phi_s, A, kind="velocity")
    np.testing.assert_allclose(Cd[:, :n], phi_s)
    np.testing.assert_allclose(Cv[:, n : 2 * n], phi_s)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(R=[0.3, -0.1, -0.5]), "R"),
        (dict(q=-1.0), "q"),
        (dict(V=0.0), "V"),
        (dict(b=-1.0), "b"),
        (dict(D=np.ones((4, 2))), "D"),
    ],
)
def test_invalid_arguments_raise_value_error(kwargs, word):
    GM, GB, GK, A0, A1, A2, D, E, R = _random_model()
    args = dict(GM=GM, GB=GB, GK=GK, A0=A0, A1=A1, A2=A2, D=D, E=E, R=R, q=1.0, V=1.0, b=1.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=word):
        aeroelastic_state_matrix(**args)


@pytest.mark.parametrize("matched", [False, True])
def test_state_matrix_derivative_along_the_flight_path(matched):
    """dA/dq of Eq. 14 (used for eigenvalue derivatives) against a central difference."""
    from app.numerics.statespace import _assemble_paired_dq

    GM, GB, GK, A0, A1, A2, D, E, R = _random_model(seed=4)
    n, b, rho, V0 = GM.shape[0], 0.6, 1.3, 2.0
    q = 1.7

    def path(qq):
        V = np.sqrt(2.0 * qq / rho) if matched else V0
        return aeroelastic_state_matrix(GM, GB, GK, A0, A1, A2, D, E, R, qq, V, b), V

    A, V = path(q)
    if matched:
        c1, c2, dc1, dc2, dvb = 0.5 * rho * V * b, 0.5 * rho * b * b, b / (2 * V), 0.0, 1.0 / (rho * V * b)
    else:
        c1, c2, dc1, dc2, dvb = q * b / V, q * b * b / V**2, b / V, b * b / V**2, 0.0
    one = np.ones(1)
    A_, dA = _assemble_paired_dq(GM[None], GB[None], GK[None], A0[:, :n], A1[:, :n], A2[:, :n], D, E[:, :n], R,
                                 q * one, c1 * one, c2 * one, V / b * one, dc1 * one, dc2 * one, dvb * one)
    h = 1e-5 * q
    fd = (path(q + h)[0] - path(q - h)[0]) / (2 * h)
    np.testing.assert_allclose(A_[0], A, rtol=1e-13, atol=1e-13)
    # Central difference: truncation O(h^2) and round-off ~1e-16/h relative to |A|.
    np.testing.assert_allclose(dA[0], fd, rtol=1e-6, atol=1e-8 * np.abs(A).max())
    if matched:
        # With rho fixed, M_bar is too: A is affine in (q, c1, V/b), and so are the crossing
        # locators' matrices (one solve per term instead of one per trial point).
        from app.numerics.statespace import _affine_dq, _affine_eq14, _affine_matrix

        K = _affine_eq14(GM, GB, GK, A0[:, :n], A1[:, :n], A2[:, :n], D, E[:, :n], R, c2)
        np.testing.assert_allclose(_affine_matrix(K, q * one, c1 * one, V / b * one)[0], A,
                                   rtol=1e-13, atol=1e-13 * np.abs(A).max())
        np.testing.assert_allclose(_affine_dq(K, dc1 * one, dvb * one)[0], dA[0],
                                   rtol=1e-12, atol=1e-13 * np.abs(dA).max())
