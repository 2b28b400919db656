"""Root-locus tracking and crossing search against closed forms and published values."""

import numpy as np
import pytest

from app.numerics.stability import find_crossings, flutter_search, root_locus
from app.numerics.rfa import fit_minimum_state
from app.numerics.statespace import AeroelasticSystem, FlightConditions
from app.numerics.theodorsen import typical_section_gaf, typical_section_model

# Theodorsen typical section (Bisplinghoff/Hodges & Pierce case):
# a = -1/5, x_theta = 0.1, mu = 20, r^2 = 6/25, omega_h/omega_theta = 2/5.
# Exact frequency-domain flutter: U/(b omega_theta) = 2.184, omega/omega_theta = 0.649.
TS = dict(a=-0.2, x_theta=0.1, mu=20.0, r2=0.24, omega_h_over_omega_theta=0.4)
U_F_PUBLISHED, W_F_PUBLISHED = 2.184, 0.649


def _quasi_static(GM, GB, GK, A0, A1=None, b=1.0, k_range=None):
    n = GM.shape[0]
    z = np.zeros((n, n))
    return AeroelasticSystem(GM, GB, GK, A0, z if A1 is None else A1, z, np.zeros((n, 0)),
                             np.zeros((0, n)), np.zeros(0), b=b, k_range=k_range)


def _three_crossing_system(k_range=None):
    """Block-diagonal 4-DOF system with three closed-form crossings (V = b = 1).

    * omega = 0.5 mode, A0 = -1/8: divergence at q_D = 0.25 / 0.125 = 2,
      d lambda / dq = 0.125 / 0.05 = 2.5 there.
    * omega = 1, 2 modes, GB = 0.02 I, A0 = [[0, 1], [-1, 0]]: K_bar eigenvalues
      2.5 +/- i sqrt(q^2 - 2.25); Re(lambda) = 0 when Im(mu)^2 = beta^2 Re(mu):
      q_F = sqrt(0.02^2 * 2.5 + 1.5^2), omega_F = sqrt(2.5).
    * omega = 3 mode, GB = -0.1, A1 = 0.1: B_bar = 0.1 (q - 1), stabilizing
      crossing at q = 1 with omega = 3 and d Re / dq = -0.05.
    """
    GM = np.eye(4)
    GK = np.diag([0.25, 1.0, 4.0, 9.0])
    GB = np.diag([0.05, 0.02, 0.02, -0.1])
    A0 = np.zeros((4, 4))
    A0[0, 0] = -0.125
    A0[1, 2], A0[2, 1] = 1.0, -1.0
    A1 = np.zeros((4, 4))
    A1[3, 3] = 0.1
    return _quasi_static(GM, GB, GK, A0, A1, k_range=k_range)


def test_all_crossings_closed_form_ordered_and_labelled():
    res = flutter_search(_three_crossing_system(), (0.0, 2.5), V=1.0)
    c = res.crossings
    assert [x.kind for x in c] == ["flutter", "flutter", "divergence"]
    assert [x.direction for x in c] == ["stabilizing", "destabilizing", "destabilizing"]
    q_F = np.sqrt(0.02**2 * 2.5 + 1.5**2)
    # Brent tolerance |dq|/q <= 1e-6 (grid step is 0.025, i.e. 2 % of q).
    assert c[0].q == pytest.approx(1.0, rel=1e-6)
    assert c[1].q == pytest.approx(q_F, rel=1e-6)
    assert c[2].q == pytest.approx(2.0, rel=1e-6)
    assert c[0].omega == pytest.approx(3.0, rel=1e-6)
    assert c[1].omega == pytest.approx(np.sqrt(2.5), rel=1e-6)
    assert c[1].k == pytest.approx(np.sqrt(2.5), rel=1e-6)  # b = V = 1
    assert c[2].omega == 0.0
    assert c[0].slope == pytest.approx(-0.05, rel=1e-4)
    assert c[1].slope > 0
    assert c[2].slope == pytest.approx(2.5, rel=1e-3)
    # Branch identity: modes numbered by ascending q = 0 natural frequency.
    assert c[0].mode == 4 and c[0].branch_omega0 == pytest.approx(3.0)
    assert c[1].mode in (2, 3)
    assert c[2].mode == 1 and c[2].branch_omega0 == pytest.approx(0.5)
    # Participation: the flutter eigenvector lives in modes 2-3 only, the divergence one in mode 1.
    assert np.all(c[1].participation[[0, 3]] < 1e-8) and c[1].participation.max() == pytest.approx(1.0)
    np.testing.assert_allclose(c[2].participation, [1, 0, 0, 0], atol=1e-8)
    assert res.flutter is c[1] and res.divergence is c[2] and res.first_instability is c[1]


def test_crossings_outside_aero_k_range_are_flagged_not_reported():
    res = flutter_search(_three_crossing_system(k_range=(0.0, 1.0)), (0.0, 2.5), V=1.0)
    # k = 3 and k = 1.58 exceed k_max = 1; divergence (k = 0) stays valid.
    assert [x.kind for x in res.crossings] == ["divergence"]
    assert sorted(x.k for x in res.spurious) == pytest.approx([np.sqrt(2.5), 3.0], rel=1e-6)
    assert all(not x.valid for x in res.spurious)
    assert res.flutter is None


@pytest.mark.parametrize("eps", [0.0, 0.02])
def test_tracking_through_crossing_and_veering_branches(eps):
    """K_bar = [[1 + 2q, eps q], [eps q, 4 - 2q]]: frequencies cross at q = 0.75.

    eps = 0: a true crossing, each branch keeps its uncoupled root.
    eps > 0: veering, the continuous branches are the analytic mu_-/mu_+.
    """
    GM, GB, GK = np.eye(2), np.zeros((2, 2)), np.diag([1.0, 4.0])
    A0 = np.array([[2.0, eps], [eps, -2.0]])
    loc = root_locus(_quasi_static(GM, GB, GK, A0), (0.0, 1.4), V=1.0, n_points=41)
    q = loc.q
    if eps == 0.0:
        mu1, mu2 = 1.0 + 2.0 * q, 4.0 - 2.0 * q
    else:
        half = np.sqrt(((3.0 - 4.0 * q) / 2.0) ** 2 + (eps * q) ** 2)
        mu1, mu2 = 2.5 - half, 2.5 + half
    # Analytic undamped roots lambda = i sqrt(mu); round-off agreement.
    np.testing.assert_allclose(loc.mode(1), 1j * np.sqrt(mu1), atol=1e-9)
    np.testing.assert_allclose(loc.mode(2), 1j * np.sqrt(mu2), atol=1e-9)
    lower = loc.roots[:, loc.structural(upper_only=False)]
    assert np.all(np.abs(lower.real) < 1e-9)
    assert loc.unresolved_steps == 0
    assert [loc.branches[i].omega0 for i in loc.structural()] == pytest.approx([1.0, 2.0])


def test_lag_branches_identified_at_q0():
    GM, GB, GK = np.eye(2), 0.01 * np.eye(2), np.diag([1.0, 9.0])
    R = np.array([-0.3, -1.2])
    rng = np.random.default_rng(0)
    sys_ = AeroelasticSystem(GM, GB, GK, 0.1 * rng.standard_normal((2, 2)), np.zeros((2, 2)),
                             np.zeros((2, 2)), rng.standard_normal((2, 2)), rng.standard_normal((2, 2)),
                             R, b=0.5)
    loc = root_locus(sys_, (0.0, 1.0), V=2.0, n_points=21)
    lags = loc.lags()
    assert len(lags) == 2 and len(loc.structural()) == 2
    # (V / b) R at q = 0
    np.testing.assert_allclose(sorted(loc.roots[0, lags].real), sorted(4.0 * R), rtol=1e-12)
    assert [loc.branches[i].lag for i in lags] == [0, 1]
    z = loc.damping[0, loc.structural()]
    np.testing.assert_allclose(z, [0.005, 0.01 / 6.0], rtol=1e-9)  # zeta = GB / (2 omega)


@pytest.mark.parametrize("a, b", [(-0.2, 1.0), (0.2, 0.5)])
def test_divergence_closed_form_quasi_steady(a, b):
    # CG on the elastic axis: no inertial coupling, so the steady model has no
    # coalescence flutter and divergence is the only crossing.
    M, K = typical_section_model(a, 0.0, 20.0, 0.25, 0.4, b=b)
    GB = 0.01 * np.sqrt(np.diag(K) * np.diag(M)) * np.eye(2)
    # Steady thin-airfoil lift (slope 2 pi on chord 2b) and its moment about the
    # elastic axis, internal sign (Eq. 14): K_bar = K + q Q(0).
    Q0 = np.array([[0.0, 4.0 * np.pi * b], [0.0, -4.0 * np.pi * b * b * (a + 0.5)]])
    q_D = K[1, 1] / (4.0 * np.pi * b * b * (a + 0.5))
    res = flutter_search(_quasi_static(M, GB, K, Q0, b=b), (0.0, 1.5 * q_D), V=1.0)
    assert [(c.kind, c.direction) for c in res.crossings] == [("divergence", "destabilizing")]
    # Closed form within 0.5 % (Brent to 1e-6 in practice).
    assert res.divergence.q == pytest.approx(q_D, rel=5e-3)
    assert res.divergence.mode == 2  # the pitch mode (higher in vacuo frequency)


def test_undamped_coalescence_flutter_leaves_the_axis():
    """Undamped 2-DOF, K_bar eigenvalues 2.5 +/- sqrt(2.25 - q^2): roots leave Re = 0 at q = 1.5."""
    GM, GB, GK = np.eye(2), np.zeros((2, 2)), np.diag([1.0, 4.0])
    A0 = np.array([[0.0, 1.0], [-1.0, 0.0]])
    res = flutter_search(_quasi_static(GM, GB, GK, A0), (0.0, 2.0), V=1.0)
    assert len(res.crossings) == 1
    f = res.flutter
    # Bisection to |dq|/q <= 1e-6.
    assert f.q == pytest.approx(1.5, rel=1e-6)
    assert f.omega == pytest.approx(np.sqrt(2.5), rel=1e-3)  # sqrt(q - q_c) sensitivity


@pytest.fixture(scope="module")
def typical_section_tables():
    M, K = typical_section_model(**TS)
    k = np.linspace(0.0, 2.0, 41)
    return M, K, k, typical_section_gaf(k, TS["a"])


@pytest.mark.parametrize("n_lags", [6, 8])
def test_typical_section_flutter_from_minimum_state_model(typical_section_tables, n_lags):
    M, K, k, Q = typical_section_tables
    fit = fit_minimum_state(k, Q, n_lags=n_lags)
    sys_ = AeroelasticSystem.from_rfa(M, np.zeros((2, 2)), K, fit, b=1.0, k_range=(k[0], k[-1]))
    # Matched flight (rho = 1, b = omega_theta = 1): V is U/(b omega_theta).
    res = flutter_search(sys_, V_range=(0.0, 3.0), condition="matched", rho=1.0)
    f = res.flutter
    # Published exact values within 0.3 %.
    assert f.V == pytest.approx(U_F_PUBLISHED, rel=3e-3)
    assert f.omega == pytest.approx(W_F_PUBLISHED, rel=3e-3)
    assert f.k == pytest.approx(f.omega / f.V, rel=1e-12)
    assert f.rho == 1.0 and f.q == pytest.approx(0.5 * f.V**2, rel=1e-12)
    # Divergence of the same model: q_D = K_aa / (4 pi b^2 (a + 1/2)) = 4.0 here, within 0.5 %.
    q_D = K[1, 1] / (4.0 * np.pi * 0.3)
    assert res.divergence.q == pytest.approx(q_D, rel=5e-3)
    assert res.root_locus.unresolved_steps <= 2
    # Non-matched search at the flutter speed must meet the same point.
    res_nm = flutter_search(sys_, (0.0, 4.0), V=f.V)
    assert res_nm.flutter.q == pytest.approx(f.q, rel=1e-5)


def test_invalid_arguments():
    sys_ = _three_crossing_system()
    with pytest.raises(ValueError, match="V"):
        flutter_search(sys_, (0.0, 1.0))
    with pytest.raises(ValueError, match="rho"):
        flutter_search(sys_, (0.0, 1.0), condition="matched")
    with pytest.raises(ValueError, match="q_range"):
        flutter_search(sys_, (1.0, 0.5), V=1.0)
    with pytest.raises(ValueError, match="condition"):
        flutter_search(sys_, (0.0, 1.0), V=1.0, condition="sideways")


# ---------------------------------------------------------------------------
# batched sweep over structural variations
# ---------------------------------------------------------------------------
from app.numerics.stability import flutter_sweep  # noqa: E402


def _aero_14(seed=1):
    """14-mode, 8-lag Eq. 13 model of the size of the paper's example (AFW frequencies, Table 2)."""
    rng = np.random.default_rng(seed)
    f_hz = np.array([7.02, 7.86, 13.07, 16.16, 27.41, 38.27, 39.64, 41.14, 49.92, 51.64, 57.50, 59.64, 71.63, 80.0])
    R = np.array([-0.1, -0.2, -0.35, -0.55, -0.8, -1.1, -1.5, -2.0])
    n, m = f_hz.size, R.size
    omega = 2 * np.pi * f_hz
    A0 = 0.05 * rng.standard_normal((n, n))
    for i in range(n - 1):
        A0[i, i + 1] += 1.5
        A0[i + 1, i] -= 1.5
    A0 *= 40.0
    A1 = 40.0 * (np.eye(n) + 0.05 * rng.standard_normal((n, n)))
    A2 = 0.8 * np.eye(n)
    D = 4.0 * rng.standard_normal((n, m))
    E = 0.1 * rng.standard_normal((m, n))
    return omega, A0, A1, A2, D, E, R


def test_sweep_closed_form_two_dof_family():
    """GK = diag(w1^2, w2^2), A0 = [[0, 1], [-1, 0]], GB = beta I, per variation:

    q_F = sqrt(beta^2 (w1^2 + w2^2)/2 + ((w2^2 - w1^2)/2)^2), omega_F = sqrt((w1^2 + w2^2)/2).
    """
    w1 = np.array([1.0, 1.0, 0.8, 1.2, 1.0])
    w2 = np.array([2.0, 2.5, 1.9, 3.0, 1.5])
    beta = 0.02
    GK = np.zeros((5, 2, 2))
    GK[:, 0, 0], GK[:, 1, 1] = w1**2, w2**2
    A0 = np.array([[0.0, 1.0], [-1.0, 0.0]])
    z = np.zeros((2, 2))
    res = flutter_sweep(np.eye(2), beta * np.eye(2), GK, A0, z, z, np.zeros((2, 0)), np.zeros((0, 2)),
                        np.zeros(0), 1.0, (0.0, 5.0), V=1.0)
    re_mu = 0.5 * (w1**2 + w2**2)
    q_F = np.sqrt(beta**2 * re_mu + (0.5 * (w2**2 - w1**2)) ** 2)
    # Crossing tolerance |dq|/q <= 1e-6.
    np.testing.assert_allclose(res.q_F, q_F, rtol=1e-6)
    np.testing.assert_allclose(res.omega_F, np.sqrt(re_mu), rtol=1e-6)
    np.testing.assert_allclose(res.k_F, np.sqrt(re_mu), rtol=1e-6)  # b = V = 1
    assert np.all(res.n_crossings == 1) and np.all(np.isnan(res.q_D)) and np.all(res.mode_D == -1)
    assert set(res.mode.tolist()) <= {1, 2}


def test_sweep_closed_form_crossings_of_the_4dof_system():
    """Three variations of the 4-DOF system: its three closed-form crossings scale with GK."""
    base = _three_crossing_system()
    s = np.array([1.0, 1.2, 0.9])
    GK = base.GK[None] * s[:, None, None]
    GB = np.broadcast_to(base.GB, GK.shape)
    res = flutter_sweep(base.GM, GB, GK, base.A0, base.A1, base.A2, base.D, base.E, base.R, base.b,
                        (0.0, 3.0), V=1.0)
    # Divergence: 0.25 s / 0.125; stabilizing omega = 3 mode stays at q = 1 (B_bar = 0.1 (q - 1)).
    np.testing.assert_allclose(res.q_D, 2.0 * s, rtol=1e-6)
    assert np.all(res.mode_D == 1)
    # Flutter of the 1-2 pair: K_bar = s diag(1, 4) + q [[0, 1], [-1, 0]], GB = 0.02.
    q_F = np.sqrt(0.02**2 * 2.5 * s + (1.5 * s) ** 2)
    np.testing.assert_allclose(res.q_F, q_F, rtol=1e-6)
    np.testing.assert_allclose(res.omega_F, np.sqrt(2.5 * s), rtol=1e-6)
    # Stabilizing crossing (q = 1, inside [0, 3]), flutter, divergence, plus the second
    # divergence-type crossings only where they fall in range: compare with the single search.
    for i in range(3):
        one = AeroelasticSystem(base.GM, GB[i], GK[i], base.A0, base.A1, base.A2, base.D, base.E, base.R, b=1.0)
        assert res.n_crossings[i] == len(flutter_search(one, (0.0, 3.0), V=1.0).crossings)


def test_sweep_equals_single_searches_on_random_variations():
    """20 random stiffness variations of a 14-mode, 8-lag model: each sweep entry equals flutter_search."""
    omega, A0, A1, A2, D, E, R = _aero_14()
    n = omega.size
    rng = np.random.default_rng(3)
    scale = rng.uniform(0.7, 1.4, (20, n))
    GK = np.einsum("vi,ij->vij", scale, np.diag(omega**2))
    GM = np.broadcast_to(np.eye(n), GK.shape)
    GB = np.broadcast_to(np.diag(0.01 * omega), GK.shape)
    b, V, k_range = 10.0, 8000.0, (0.0, 1.5)
    res = flutter_sweep(GM, GB, GK, A0, A1, A2, D, E, R, b, (0.0, 40.0), V=V, k_range=k_range)
    assert res.q_F.shape == (20,)
    n_flutter = 0
    for i in range(20):
        one = flutter_search(AeroelasticSystem(GM[i], GB[i], GK[i], A0, A1, A2, D, E, R, b=b, k_range=k_range),
                             (0.0, 40.0), V=V)
        f, d = one.flutter, one.divergence
        assert res.n_crossings[i] == len(one.crossings)
        if f is None:
            assert np.isnan(res.q_F[i]) and res.mode[i] == -1
        else:
            n_flutter += 1
            # Both located to |dq|/q <= 1e-6: agree within twice that.
            assert res.q_F[i] == pytest.approx(f.q, rel=2e-6)
            assert res.omega_F[i] == pytest.approx(f.omega, rel=1e-5)
            assert res.V_F[i] == V and res.k_F[i] == pytest.approx(f.k, rel=1e-5)
            assert res.mode[i] == f.mode
        if d is None:
            assert np.isnan(res.q_D[i])
        else:
            assert res.q_D[i] == pytest.approx(d.q, rel=2e-6)
    assert n_flutter >= 15  # the family flutters in range: the comparison is not vacuous


def test_sweep_matched_typical_section_equals_single_search(typical_section_tables):
    M, K, k, Q = typical_section_tables
    fit = fit_minimum_state(k, Q, n_lags=6)
    s = np.array([0.8, 1.0, 1.25])
    GK = K[None] * s[:, None, None]
    res = flutter_sweep(M, np.zeros((2, 2)), GK, fit.A0, fit.A1, fit.A2, fit.D, fit.E, fit.R, 1.0,
                        V_range=(0.0, 3.0), condition="matched", rho=1.0, k_range=(k[0], k[-1]))
    # Nominal stiffness: the published Theodorsen flutter speed within 0.3 %.
    assert res.V_F[1] == pytest.approx(U_F_PUBLISHED, rel=3e-3)
    assert res.omega_F[1] == pytest.approx(W_F_PUBLISHED, rel=3e-3)
    for i in range(3):
        one = flutter_search(AeroelasticSystem.from_rfa(M, np.zeros((2, 2)), GK[i], fit, b=1.0,
                                                        k_range=(k[0], k[-1])),
                             V_range=(0.0, 3.0), condition="matched", rho=1.0)
        assert res.q_F[i] == pytest.approx(one.flutter.q, rel=2e-6)
        assert res.mode[i] == one.flutter.mode
        # q_D = 4 s: beyond q = 4.5 (V = 3) for the stiffest variation.
        if one.divergence is None:
            assert np.isnan(res.q_D[i]) and s[i] * 4.0 > 4.5
        else:
            assert res.q_D[i] == pytest.approx(one.divergence.q, rel=2e-6)


def test_sweep_invalid_arguments():
    base = _three_crossing_system()
    args = (base.GM, base.GB, base.GK, base.A0, base.A1, base.A2, base.D, base.E, base.R, 1.0)
    with pytest.raises(ValueError, match="V"):
        flutter_sweep(*args, (0.0, 1.0))
    with pytest.raises(ValueError, match="q_range"):
        flutter_sweep(*args, (1.0, 0.5), V=1.0)
    with pytest.raises(ValueError, match="GK"):
        flutter_sweep(base.GM, base.GB, np.ones((3, 2, 2)), *args[3:], (0.0, 1.0), V=1.0)
    with pytest.raises(ValueError, match="k_range"):
        flutter_sweep(*args, (0.0, 1.0), V=1.0, k_range=(1.0, 0.5))


def _dense_reference_locus(sys_, q, V):
    """Independent tracking: eigenvalues on a fine grid, optimal assignment from a linear prediction."""
    from scipy.optimize import linear_sum_assignment

    W = np.linalg.eigvals(sys_.state_matrices(FlightConditions.nonmatched(q, V)))
    tr = np.empty_like(W)
    tr[:2] = W[:2]
    r, c = linear_sum_assignment(np.abs(W[0][:, None] - W[1][None, :]))
    tr[1, r] = W[1, c]
    for i in range(2, q.size):
        pred = tr[i - 1] + (tr[i - 1] - tr[i - 2]) * (q[i] - q[i - 1]) / (q[i - 1] - q[i - 2])
        r, c = linear_sum_assignment(np.abs(pred[:, None] - W[i][None, :]))
        tr[i, r] = W[i, c]
    return tr


@pytest.mark.parametrize("seed", [3, 8])
def test_tracking_through_close_roots_equals_dense_reference(seed):
    """14 modes with random stiffness scaling: many close approaches and coalescence flutter.

    The coarse locus (25 points, close pairs assigned from their symmetric
    functions) must follow the same branches as a 4000-point reference.
    """
    omega, A0, A1, A2, D, E, R = _aero_14()
    n = omega.size
    rng = np.random.default_rng(seed)
    GK = np.diag(rng.uniform(0.7, 1.4, n) * omega**2)
    sys_ = AeroelasticSystem(np.eye(n), np.diag(0.01 * omega), GK, A0, A1, A2, D, E, R, b=10.0)
    V = 8000.0
    loc = root_locus(sys_, (0.0, 40.0), V=V)
    q = np.unique(np.concatenate([np.linspace(0.0, 40.0, 4000), loc.q]))
    ref = _dense_reference_locus(sys_, q, V)
    at = np.searchsorted(q, loc.q)
    col = [int(np.argmin(np.abs(ref[0] - loc.roots[0, j]))) for j in range(loc.roots.shape[1])]
    assert len(set(col)) == len(col)
    # The two members of a mode may swap where a pair meets the real axis (a
    # convention), so structural modes compare as pairs; lags one by one.
    groups = [[2 * k, 2 * k + 1] for k in range(n)] + [[j] for j in loc.lags()]
    for g in groups:
        mine = np.sort_complex(loc.roots[:, g])
        theirs = np.sort_complex(ref[at][:, [col[j] for j in g]])
        # Same matrices, same eigenvalues: round-off agreement.
        np.testing.assert_allclose(mine, theirs, rtol=1e-9, atol=1e-9)
    assert loc.unresolved_steps == 0


def test_crossing_slope_matched_equals_finite_difference(typical_section_tables):
    M, K, k, Q = typical_section_tables
    fit = fit_minimum_state(k, Q, n_lags=6)
    sys_ = AeroelasticSystem.from_rfa(M, np.zeros((2, 2)), K, fit, b=1.0, k_range=(k[0], k[-1]))
    f = flutter_search(sys_, V_range=(0.0, 3.0), condition="matched", rho=1.0).flutter
    h = 1e-4 * f.q
    lam = []
    for qq in (f.q - h, f.q + h):
        w = np.linalg.eigvals(sys_.state_matrices(FlightConditions.matched_from_q([qq], 1.0))[0])
        lam.append(w[np.argmin(np.abs(w - f.eigenvalue))])
    slope_fd = (lam[1].real - lam[0].real) / (2 * h)
    # Central difference, truncation O(h^2) ~ 1e-8 relative; 1e-5 allows round-off.
    assert f.slope == pytest.approx(slope_fd, rel=1e-5)
    # At the located q the real part vanishes to the location tolerance: |Re| <= slope * q_rtol * q.
    w = np.linalg.eigvals(sys_.state_matrices(FlightConditions.matched_from_q([f.q], 1.0))[0])
    assert abs(w[np.argmin(np.abs(w - f.eigenvalue))].real) <= abs(f.slope) * 1e-6 * f.q


def test_roger_repeated_lag_roots_are_tracked_without_ambiguity(typical_section_tables):
    """Roger's lag roots repeat once per mode and split as q grows: real roots in order.

    Each of the 4 lag roots appears twice (one lag state per mode) and coincides at
    q = 0; the copies separate along the real axis.  Real roots cannot pass one another
    without colliding, so their order settles the assignment: the locus has no
    ambiguous step, and flutter still meets the published value (0.3 %).
    """
    from app.numerics.rfa import fit_roger

    M, K, k, Q = typical_section_tables
    fit = fit_roger(k, Q, [-0.1, -0.3, -0.6, -1.2])
    assert fit.R.size == 8 and np.unique(fit.R).size == 4
    sys_ = AeroelasticSystem.from_rfa(M, np.zeros((2, 2)), K, fit, b=1.0, k_range=(k[0], k[-1]))
    res = flutter_search(sys_, V_range=(0.0, 3.0), condition="matched", rho=1.0)
    assert res.root_locus.unresolved_steps == 0
    assert res.flutter.V == pytest.approx(U_F_PUBLISHED, rel=3e-3)
    loc = root_locus(sys_, V_range=(0.0, 3.0), condition="matched", rho=1.0, n_points=200)
    assert loc.unresolved_steps == 0
    # Lag branches stay real and keep their order along the axis at every point.
    lags = loc.roots[:, loc.lags()]
    assert np.all(np.abs(lags.imag) <= 1e-9 * np.abs(lags).max())
    order = np.argsort(lags[1].real)
    assert np.all(np.diff(lags[1:, order].real, axis=1) >= -1e-12)
    s = np.array([0.8, 1.0, 1.25])
    sw = flutter_sweep(M, np.zeros((2, 2)), K[None] * s[:, None, None], fit.A0, fit.A1, fit.A2, fit.D, fit.E,
                       fit.R, 1.0, V_range=(0.0, 3.0), condition="matched", rho=1.0, k_range=(k[0], k[-1]))
    assert np.all(sw.unresolved_steps == 0)
    assert sw.q_F[1] == pytest.approx(res.flutter.q, rel=2e-6)


def _veering_hump(beta=0.01, g=0.01):
    """Two modes (omega 2 and 1, GB = g I, V = b = 1) whose frequencies cross at q = 3 with a weak coupling.

    ``K_bar = [[4 - q, beta q], [-beta q, 1]]`` has complex eigenvalues
    ``mu = (5 - q)/2 +/- i sqrt(beta^2 q^2 - (3 - q)^2/4)`` only in a window
    about q = 3 of width ~ 4 beta, and a branch crosses ``Re s = 0`` where
    ``Im(mu)^2 = g^2 Re(mu)``: the quadratic
    ``(beta^2 - 1/4) q^2 + (3/2 + g^2/2) q - 9/4 - 5 g^2/2 = 0``.  Outside
    the window both branches keep ``Re s = -g/2`` exactly, so the grid's
    real parts show nothing of the hump: only the two roots' close approach does.
    """
    A0 = np.array([[-1.0, beta], [-beta, 0.0]])
    system = _quasi_static(np.eye(2), g * np.eye(2), np.diag([4.0, 1.0]), A0)
    q_win = np.sort(np.roots([beta**2 - 0.25, 1.5 + 0.5 * g**2, -2.25 - 2.5 * g**2]).real)
    return system, q_win


def test_hump_flutter_narrower_than_the_grid_step_is_found():
    """A flutter window 1/7 of the default grid step: the close approach of two roots splits the step."""
    system, (q1, q2) = _veering_hump()
    q_hi = 10.0
    from app.numerics.stability.search import _N_POINTS

    assert (q2 - q1) < (q_hi / (_N_POINTS - 1)) / 7
    res = flutter_search(system, (0.0, q_hi), V=1.0)
    fl = [c for c in res.crossings if c.kind == "flutter"]
    assert [c.direction for c in fl] == ["destabilizing", "stabilizing"]
    np.testing.assert_allclose([c.q for c in fl], [q1, q2], rtol=1e-5)
    np.testing.assert_allclose([c.omega for c in fl], np.sqrt((5.0 - np.array([q1, q2])) / 2), rtol=1e-5)


def test_hump_flutter_is_missed_without_the_close_approach_split(monkeypatch):
    """The same case with the close-approach criterion switched off loses the window (the test above can fail)."""
    import app.numerics.stability.matching as matching

    system, _ = _veering_hump()
    monkeypatch.setattr(matching, "_STEP", float("inf"))
    res = flutter_search(system, (0.0, 10.0), V=1.0)
    assert not [c for c in res.crossings if c.kind == "flutter"]


def test_seeded_grid_keeps_the_grid_and_adds_only_new_inner_points():
    from app.numerics.stability.tracking import _seeded_grid

    grid = np.linspace(0.0, 10.0, 11)
    seed = np.array([-1.0, 0.0, 2.5, 2.5, 2.5 + 1e-12, 5.0 + 1e-12, 7.25, 10.0, 12.0])
    out = _seeded_grid(grid, seed, 100)
    # Every grid point stays; 2.5 and 7.25 are added once; points outside, on or next to the grid are not.
    np.testing.assert_array_equal(out, np.sort(np.concatenate([grid, [2.5, 7.25]])))
    assert _seeded_grid(grid, None, 100) is grid
    assert _seeded_grid(grid, np.array([1.5, np.nan]), 100) is grid        # a non-finite seed is not used
    assert _seeded_grid(grid, np.linspace(0.05, 9.95, 50), 40) is grid      # nor one beyond max_points


def test_search_seeded_with_the_basic_grid_finds_the_same_crossings():
    """20 stiffness variations of the 14-mode, 8-lag model, searched from the basic case's refined
    grid (that of its own crossing search) and from the default grid: the same crossings
    (kind, direction, mode), located to |dq|/q <= 1e-6 each, and fewer points left to refine."""
    omega, A0, A1, A2, D, E, R = _aero_14()
    n = omega.size
    b, V, k_range = 10.0, 8000.0, (0.0, 1.5)

    def system(scale):  # noqa: ANN001, ANN202
        GK = np.diag(scale * omega**2)
        return AeroelasticSystem(np.eye(n), np.diag(0.01 * omega), GK, A0, A1, A2, D, E, R, b=b, k_range=k_range)

    from app.numerics.stability import find_crossings

    seed = find_crossings(system(np.ones(n)), (0.0, 40.0), V=V)[2].q
    assert seed.size > 13                      # the basic case did refine: the seed adds points
    rng = np.random.default_rng(3)
    added = {"default": 0, "seeded": 0}
    n_cross = 0
    for scale in rng.uniform(0.85, 1.2, (20, n)):
        plain = flutter_search(system(scale), (0.0, 40.0), V=V)
        seeded = flutter_search(system(scale), (0.0, 40.0), V=V, seed_grid=seed)
        key = [(c.kind, c.direction, c.mode) for c in plain.crossings]
        assert [(c.kind, c.direction, c.mode) for c in seeded.crossings] == key
        for a, c in zip(plain.crossings, seeded.crossings):
            assert c.q == pytest.approx(a.q, rel=2e-6) and c.omega == pytest.approx(a.omega, rel=1e-5)
        n_cross += len(key)
        # The seeded grid holds every point of the default initial grid and of the seed.
        for pts in (np.linspace(0.0, 40.0, 13), seed):
            assert np.abs(pts[:, None] - seeded.root_locus.q[None, :]).min(axis=1).max() <= 1e-9 * 40.0
        added["default"] += plain.root_locus.q.size - 13
        added["seeded"] += seeded.root_locus.q.size - np.union1d(np.linspace(0.0, 40.0, 13), seed).size
    assert n_cross >= 20
    # Points the refinement had to insert: the seed's splits are ones the variations need too.
    assert added["seeded"] < added["default"], added


def test_seed_from_a_basic_case_without_the_hump_still_finds_the_variations_hump():
    """Built to fool the seed: the basic case's modes veer at q = 7 (its grid is refined there, not
    near q = 3), while the variation's narrow hump flutter at q = 3 lies within one default step;
    the seeded search keeps the default grid and its own splitting, so it finds the window as the
    unseeded one does (to q_rtol), and without the close-approach split neither would (test above)."""
    from app.numerics.stability import find_crossings

    variation, (q1, q2) = _veering_hump()
    A0 = np.array([[-1.0, 0.01], [-0.01, 0.0]])
    basic = _quasi_static(np.eye(2), 0.01 * np.eye(2), np.diag([8.0, 1.0]), A0)   # veers at q = 7
    seed = find_crossings(basic, (0.0, 10.0), V=1.0)[2].q
    extra = seed[np.abs(seed[:, None] - np.linspace(0.0, 10.0, 13)[None, :]).min(axis=1) > 1e-9]
    assert extra.size and np.all(np.abs(extra - 7.0) < 1.5)          # none near q = 3
    for s in (None, seed):
        fl = [c for c in flutter_search(variation, (0.0, 10.0), V=1.0, seed_grid=s).crossings if c.kind == "flutter"]
        assert [c.direction for c in fl] == ["destabilizing", "stabilizing"]
        np.testing.assert_allclose([c.q for c in fl], [q1, q2], rtol=1e-5)


def test_roots_continued_one_by_one_equal_the_stacked_solves():
    """Single-case searches continue their few roots one matrix at a time (LAPACK factorizations),
    sweeps through numpy's stacked solves: the same iterations, so the same roots, eigenvectors and
    derivatives to round-off (1e-12 relative), including a fallback where the prediction is off."""
    from app.numerics.stability.crossing import _continue_root, _derivative, _newton
    from app.numerics.stability.stacks import _Sweep

    omega, A0, A1, A2, D, E, R = _aero_14()
    sys_ = AeroelasticSystem(np.eye(omega.size), np.diag(0.04 * omega), np.diag(omega**2), A0, A1, A2, D, E, R,
                             b=1.0)
    sweep = _Sweep(sys_, None, 1.0)
    q = np.array([50.0, 400.0, 2000.0])
    A, dA = sweep.paired_d(None, q)
    W = np.linalg.eigvals(A)
    j = np.abs(W.imag - 2 * np.pi * np.array([[7.5], [14.0], [40.0]])).argmin(axis=1)
    lam0 = W[np.arange(3), j]
    # The third prediction is far off: one-by-one and stacked take the full eigensolution alike.
    pred = lam0 * np.array([1 + 1e-3, 1 - 2e-4j, 1.3])
    tol = np.array([1.0, 1.0, 1e-3 * abs(lam0[2])])
    for x0, fresh in ((None, True), (np.ones((3, A.shape[-1])), False)):
        l1, x1 = _continue_root(A, pred, x0, fresh, tol, each=True)
        l2, x2 = _continue_root(A, pred, x0, fresh, tol, each=False)
        np.testing.assert_allclose(l1, l2, rtol=1e-12)
        phase = np.einsum("ei,ei->e", x2.conj(), x1)
        np.testing.assert_allclose(np.abs(phase), 1.0, rtol=1e-10)
        np.testing.assert_allclose(_derivative(A, dA, l1, x1, each=True), _derivative(A, dA, l2, x2, each=False),
                                   rtol=1e-9)
    # A whole Newton location, one by one against stacked.
    flut = flutter_search(sys_, V_range=(1.0, 200.0), condition="matched", rho=1.0).crossings
    assert flut
    qa = np.array([0.97 * c.q for c in flut])
    qb = np.array([1.03 * c.q for c in flut])
    Wa, Wb = (np.linalg.eigvals(sweep.paired_d(None, x)[0]) for x in (qa, qb))
    la = np.array([w[np.abs(w - c.eigenvalue).argmin()] for w, c in zip(Wa, flut)])
    lb = np.array([w[np.abs(w - c.eigenvalue).argmin()] for w, c in zip(Wb, flut)])
    r1 = _newton(sweep.paired_d, qa, qb, la, lb, 1e-9, each=True)
    r2 = _newton(sweep.paired_d, qa, qb, la, lb, 1e-9, each=False)
    np.testing.assert_allclose(r1[0], r2[0], rtol=1e-9)
    np.testing.assert_allclose(r1[0], [c.q for c in flut], rtol=2e-6)
    np.testing.assert_allclose(r1[1], r2[1], rtol=1e-9)


def test_crossings_are_located_far_beyond_q_rtol():
    """Newton on Re lambda converges quadratically when each trial root is at round-off: the last
    correction is below q_rtol = 1e-6, so the error left is of order its square.  On a stiff model
    (omega up to 2 pi 80 rad/s: sum|A| ~ 1e6 |lambda|) a root left at a residual of 1e-13 sum|A|
    was 1e-7 off in relative terms, and the crossings then only 6e-8 from the reference; the
    reference is the same search at q_rtol = 1e-12.  Tolerance: 1e-8 (measured 3e-10)."""
    omega, A0, A1, A2, D, E, R = _aero_14()
    rng = np.random.default_rng(3)
    errs = []
    for _ in range(12):
        GK = np.diag(omega**2 * rng.uniform(0.7, 1.3, omega.size))
        sys_ = AeroelasticSystem(np.eye(omega.size), np.diag(0.02 * omega), GK, A0, A1, A2, D, E, R, b=1.0)
        kw = dict(V_range=(1.0, 200.0), condition="matched", rho=1.0)
        ref = find_crossings(sys_, q_rtol=1e-12, **kw)[0]
        got = find_crossings(sys_, **kw)[0]
        assert [c.mode for c in got] == [c.mode for c in ref]
        errs += [abs(a.q / b.q - 1) for a, b in zip(got, ref)]
    assert len(errs) >= 30
    assert max(errs) <= 1e-8
