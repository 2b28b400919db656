"""Fictitious-mass method against direct full-order eigen solutions.

References are independent of the code under test: dense LAPACK
(``scipy.linalg.eigh``) on the full-order matrices of the actual structure,
exact static condensation for massless DOFs, and the paper's identities
(Eqs. 8, 19, 22) evaluated from the returned arrays.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from app.examples.lattice import lattice_model
from app.numerics import fm
from app.numerics.fm import (
    ReducedModel,
    build_reduced_model,
    damping_GB_b,
    damping_GB_ba,
    direct_modes,
    fictitious_mass_modes,
    solve_variations,
)
from app.numerics.variations import assemble_variation, mass_family, spring_family

N_F = 12
MF_VALUE = 0.03  # fictitious pitch inertia, ~6x the store's own pitch inertia
CASES = (0.03, 21.0)  # spring reduced 97 % and increased 2000 %


def _dense_modes(K, M, k, shift=1.0):
    """Lowest k modes by dense LAPACK in reciprocal form, M v = mu (K + c M) v.

    The lattice's K spans ~10 decades (stiff links, tiny rotary inertia), so
    eigh(K, M) would carry an absolute error eps*lambda_max (~1e-7 relative)
    into the lowest modes; the reciprocal form resolves them to round-off.
    """
    n = K.shape[0]
    Md = M.toarray()
    mu, V = sla.eigh(Md, K.toarray() + shift * Md, subset_by_index=[n - k, n - 1])
    V = V[:, ::-1]
    V = V / np.sqrt(np.einsum("ij,ij->j", V, Md @ V))  # M-normalized
    return 1.0 / mu[::-1] - shift, V


def _dense_freqs(K, M, k):
    return np.sqrt(np.maximum(_dense_modes(K, M, k)[0], 0.0))


def _point_mass(n, dof, value):
    return sp.csr_matrix(([value], ([dof], [dof])), shape=(n, n))


@pytest.fixture(scope="module")
def plate():
    lm = lattice_model(300, seed=1)
    i, j = lm.spring_dofs
    fam = spring_family("k_pitch", lm.n, i, j, nominal=lm.spring_stiffness)
    Mf = _point_mass(lm.n, i, MF_VALUE)
    modes = fictitious_mass_modes(lm.K, lm.M, Mf, N_F)
    model = build_reduced_model(lm.K, lm.M, Mf, modes, [fam], [lm.spring_stiffness], zeta=0.01)
    return lm, fam, Mf, modes, model


def _case_values(lm):
    return np.array([[c * lm.spring_stiffness] for c in CASES])


def test_large_stiffness_variation_accuracy_with_and_without_fm(plate):
    lm, fam, Mf, modes, model = plate
    V = _case_values(lm)
    sol = solve_variations(model, V)
    plain = build_reduced_model(lm.K, lm.M, None, fictitious_mass_modes(lm.K, lm.M, None, N_F),
                                [fam], [lm.spring_stiffness])
    sol0 = solve_variations(plain, V)
    for r, v in enumerate(V):
        dK, dM = assemble_variation([fam], v, lm.n)
        ref = _dense_freqs(lm.K + dK, lm.M + dM, N_F // 2)
        err_fm = np.max(np.abs(sol.omega_a[r, : N_F // 2] / ref - 1.0))
        err_plain = np.max(np.abs(sol0.omega_a[r, : N_F // 2] / ref - 1.0))
        # paper: < 0.9 % over the whole range with one fictitious mass; we ask 0.5 %
        assert err_fm < 5e-3, (v, err_fm)
        # without fictitious masses the fixed modes cannot follow the change
        assert err_plain > 10 * err_fm and err_plain > 1e-2, (v, err_plain, err_fm)


def test_eq8_basic_normalization(plate):
    lm, fam, Mf, modes, model = plate
    phi_f = modes.phi_f
    dK_b, dM_b = assemble_variation([fam], model.basic_values, lm.n)
    # Eq. 6/8 assembled literally: GM_f - phi_f^T (M_f - dM_b) phi_f
    GM_f = phi_f.T @ ((lm.M + Mf) @ phi_f)
    GM_fb = GM_f - phi_f.T @ ((Mf - dM_b) @ phi_f)
    GK_fb = phi_f.T @ (lm.K @ phi_f) + phi_f.T @ (dK_b @ phi_f)
    chi_b = model.chi_b
    assert np.allclose(GM_f, np.eye(N_F), atol=1e-10)  # Eq. 2
    assert np.allclose(chi_b.T @ GM_fb @ chi_b, np.eye(N_F), atol=1e-10)  # Eq. 8
    scale = model.omega_b[-1] ** 2
    assert np.allclose(chi_b.T @ GK_fb @ chi_b, np.diag(model.omega_b**2), atol=1e-9 * scale)  # Eq. 9
    assert np.allclose(model.phi_b, phi_f @ chi_b, atol=1e-13)  # Eq. 10


def test_eq19_and_eq22(plate):
    lm, fam, Mf, modes, model = plate
    V = np.linspace(0.03, 21.0, 7)[:, None] * lm.spring_stiffness
    sol = solve_variations(model, V)
    I = np.eye(N_F)
    XtMX = np.swapaxes(sol.chi_a, 1, 2) @ sol.GM_ba @ sol.chi_a
    assert np.max(np.abs(XtMX - I)) < 1e-10  # Eq. 19
    XtKX = np.swapaxes(sol.chi_a, 1, 2) @ sol.GK_ba @ sol.chi_a
    sc = np.max(sol.omega_a**2)
    assert np.max(np.abs(XtKX - sol.omega_a[:, None, :] ** 2 * I)) < 1e-10 * sc
    zeta = np.linspace(0.005, 0.02, N_F)
    GB = damping_GB_ba(sol.GM_ba, sol.chi_a, sol.omega_a, zeta)
    XtBX = np.swapaxes(sol.chi_a, 1, 2) @ GB @ sol.chi_a
    expected = 2.0 * zeta * sol.omega_a
    assert np.max(np.abs(XtBX - expected[:, None, :] * I)) < 1e-10 * np.max(expected)  # Eq. 22
    # method with the model's zeta agrees with the free function
    assert np.allclose(sol.GB_ba(), damping_GB_ba(sol.GM_ba, sol.chi_a, sol.omega_a, 0.01))


def test_eq23_equals_eq6(plate):
    lm, fam, Mf, modes, model = plate
    phi_f = modes.phi_f
    for c in (0.03, 0.4, 3.0, 21.0):
        v = c * lm.spring_stiffness
        dK, dM = assemble_variation([fam], [v], lm.n)
        # Eq. 6 for this variation, straight from the fictitious-mass modes
        GM6 = np.eye(N_F) - phi_f.T @ ((Mf - dM) @ phi_f)
        GK6 = np.diag(modes.omega_f**2) + phi_f.T @ (dK @ phi_f)
        w6 = np.sqrt(np.maximum(sla.eigh(GK6, GM6, eigvals_only=True), 0.0))
        wa = solve_variations(model, [v]).omega_a[0]
        assert np.allclose(wa, w6, rtol=1e-9, atol=0)


def test_basic_case_reproduces_basic_modes_and_damping(plate):
    lm, fam, Mf, modes, model = plate
    sol = solve_variations(model, model.basic_values)
    assert np.allclose(sol.omega_a[0], model.omega_b, rtol=1e-12)
    assert np.allclose(np.abs(sol.chi_a[0]), np.eye(N_F), atol=1e-10)
    GB_b = damping_GB_b(model.omega_b, 0.01)
    assert np.allclose(GB_b, np.diag(0.02 * model.omega_b))  # Eq. 15
    assert np.allclose(sol.GB_ba()[0], GB_b, atol=1e-10 * GB_b.max())  # Eq. 21 -> Eq. 15


def _explicit_relative_residual(lm, fams, model, v, sol, r):
    dK, dM = assemble_variation(fams, v, lm.n)
    X = model.phi_b @ sol.chi_a[r]
    KX = (lm.K + dK) @ X
    MX = (lm.M + dM) @ X
    lam = sol.lambda_a[r]
    return np.linalg.norm(KX - MX * lam, axis=0) / (
        np.linalg.norm(KX, axis=0) + np.abs(lam) * np.linalg.norm(MX, axis=0)
    )


def _explicit_energy_residual(lm, fams, model, v, sol, r):
    """eta = ||r||_{B_a^-1} / ||x||_{B_a} with dense actual matrices, B_a = K_a - sigma M_a."""
    dK, dM = assemble_variation(fams, v, lm.n)
    Ka, Ma = (lm.K + dK).toarray(), (lm.M + dM).toarray()
    sigma = model.energy.sigma
    B = Ka - sigma * Ma
    X = model.phi_b @ sol.chi_a[r]
    lam = sol.lambda_a[r]
    R = Ka @ X - (Ma @ X) * lam
    num = np.einsum("ij,ij->j", R, np.linalg.solve(B, R))
    den = np.einsum("ij,ij->j", X, B @ X)
    return np.sqrt(num / den)


def test_energy_residual_equals_explicit_full_order_residual():
    """The build-time Gram and low-rank (Woodbury) pieces give the energy-norm residual
    of the actual structure exactly: two families, a spring (stiffness) and a mass."""
    lm = lattice_model(300, seed=2)
    i, j = lm.spring_dofs
    fams = [
        spring_family("k", lm.n, i, j, nominal=lm.spring_stiffness),
        mass_family("m_store", lm.n, [j - 2], nominal=float(lm.M.diagonal()[j - 2])),
    ]
    Mf = _point_mass(lm.n, i, MF_VALUE)
    modes = fictitious_mass_modes(lm.K, lm.M, Mf, 10)
    model = build_reduced_model(lm.K, lm.M, Mf, modes, fams, [lm.spring_stiffness, 0.05])
    assert model.energy.exact and model.energy.D.size == 2
    V = np.array([[0.03 * lm.spring_stiffness, 0.02], [21 * lm.spring_stiffness, 0.2],
                  [lm.spring_stiffness, 0.05]])
    sol = solve_variations(model, V)
    for r, v in enumerate(V):
        ref = _explicit_energy_residual(lm, fams, model, v, sol, r)
        big = ref > 1e-6
        # same quantity, different round-off: 1e-6 relative where it is resolvable
        assert np.allclose(sol.eta[r][big], ref[big], rtol=1e-6, atol=0), (sol.eta[r], ref)
        assert np.all(np.abs(sol.eta[r][~big] - ref[~big]) < 1e-7)


def test_error_estimate_bounds_the_actual_frequency_error(plate):
    """Estimated vs direct full-order frequency error over a wide spring range: the estimate is
    never below the actual error where that is resolvable (1e-7), and within 30x above it."""
    lm, fam, Mf, modes, model = plate
    k0 = lm.spring_stiffness
    values = np.geomspace(0.02, 30.0, 9) * k0
    sol = solve_variations(model, values[:, None])
    real = [m for m in range(N_F) if m not in model.fictitious_modes][: N_F // 2]
    for r, v in enumerate(values):
        dK, dM = assemble_variation([fam], [v], lm.n)
        lam = _dense_modes(lm.K + dK, lm.M + dM, N_F)[0]
        err = np.abs(sol.omega_a[r, real] / np.sqrt(lam[real]) - 1)
        est = sol.error[r, real]
        big = err > 1e-7
        assert np.all(est[big] >= err[big]), (v / k0, est, err)
        assert np.all(est[big] <= 30 * err[big] + 1e-6), (v / k0, est, err)


def test_residual_grows_outside_the_basis_range(plate):
    lm, fam, *_ = plate
    plain = build_reduced_model(lm.K, lm.M, None, fictitious_mass_modes(lm.K, lm.M, None, N_F),
                                [fam], [lm.spring_stiffness])
    k0 = lm.spring_stiffness
    sol = solve_variations(plain, [[k0], [0.7 * k0], [0.3 * k0], [0.03 * k0]])
    worst = sol.error[:, : N_F // 2].max(axis=1)
    # the nominal case is exactly spanned by its own modes
    assert worst[0] < 1e-6
    assert np.all(np.diff(worst) > 0), worst
    assert sol.flagged[3].any() and not sol.flagged[0].any()


def test_fictitious_mode_is_the_unrealistic_one(plate):
    lm, fam, Mf, modes, model = plate
    assert modes.mf_rank == 1 and len(model.fictitious_modes) == 1
    lam, ref = _dense_modes(lm.K, lm.M, N_F + 10)
    Mref = ref.T @ (lm.M @ model.phi_b)  # modal participation; rows are M-normalized direct modes
    mac = Mref**2 / np.sum(model.phi_b * (lm.M @ model.phi_b), axis=0)[None, :]
    best = np.argmax(mac, axis=0)
    realistic = (mac.max(axis=0) > 0.99) & (
        np.abs(model.omega_b / np.sqrt(lam[best]) - 1.0) < 1e-2
    )
    # exactly one basic mode has no counterpart among the real structure's modes
    assert np.flatnonzero(~realistic).tolist() == model.fictitious_modes
    sol = solve_variations(model, _case_values(lm))
    assert sol.flagged[:, model.fictitious_modes[0]].all()


def test_mode_shapes_at_requested_dofs(plate):
    lm, fam, Mf, modes, model = plate
    v = 0.03 * lm.spring_stiffness
    dofs = np.arange(0, lm.n, 7)
    sol = solve_variations(model, [v], dofs=dofs)
    assert sol.mode_shapes.shape == (1, dofs.size, N_F)
    assert np.allclose(sol.mode_shapes[0], (model.phi_b @ sol.chi_a[0])[dofs])
    dK, dM = assemble_variation([fam], [v], lm.n)
    _, ref = _dense_modes(lm.K + dK, lm.M + dM, 4)
    for k in range(4):
        a, b = sol.mode_shapes[0][:, k], ref[dofs, k]
        mac = (a @ b) ** 2 / ((a @ a) * (b @ b))
        assert mac > 0.999, (k, mac)


def test_batch_equals_single_cases(plate):
    lm, fam, Mf, modes, model = plate
    V = np.linspace(0.02, 25.0, 9)[:, None] * lm.spring_stiffness
    batch = solve_variations(model, V, dofs=[1, 5])
    for r in range(V.shape[0]):
        one = solve_variations(model, V[r], dofs=[1, 5])
        assert np.allclose(batch.omega_a[r], one.omega_a[0], rtol=1e-12, atol=0)
        assert np.allclose(batch.chi_a[r], one.chi_a[0], rtol=1e-10, atol=1e-12)
        assert np.allclose(batch.error[r], one.error[0], rtol=1e-8, atol=1e-14)
        assert np.allclose(batch.mode_shapes[r], one.mode_shapes[0], rtol=1e-10, atol=1e-14)
    # mapping form of the values
    named = solve_variations(model, {"k_pitch": float(V[3, 0])})
    assert np.allclose(named.omega_a[0], batch.omega_a[3], rtol=1e-12)


def test_free_free_rigid_body_modes_lanczos(monkeypatch):
    # force the sparse shift-invert path on a small free-free model
    monkeypatch.setattr(fm, "DENSE_MAX_N", 50)
    lm = lattice_model(300, seed=3, free_free=True)
    i, j = lm.spring_dofs
    fam = spring_family("k", lm.n, i, j, nominal=lm.spring_stiffness)
    Mf = _point_mass(lm.n, i, MF_VALUE)
    modes = fictitious_mass_modes(lm.K, lm.M, Mf, N_F)
    assert modes.method == "lanczos"
    ref_f = _dense_freqs(lm.K, lm.M + Mf, N_F)
    assert np.array_equal(modes.omega_f[:3], np.zeros(3))  # three rigid modes, clipped
    assert np.allclose(modes.omega_f[3:], ref_f[3:], rtol=1e-9)
    B = (lm.M + Mf).toarray()
    assert np.allclose(modes.phi_f.T @ B @ modes.phi_f, np.eye(N_F), atol=1e-10)
    model = build_reduced_model(lm.K, lm.M, Mf, modes, [fam], [lm.spring_stiffness])
    sol = solve_variations(model, _case_values(lm))
    assert np.all(sol.omega_a[:, :3] == 0.0) and not sol.unstable.any()
    for r, v in enumerate(_case_values(lm)):
        dK, dM = assemble_variation([fam], v, lm.n)
        ref = _dense_freqs(lm.K + dK, lm.M + dM, N_F // 2)
        assert np.max(np.abs(sol.omega_a[r, 3: N_F // 2] / ref[3:] - 1.0)) < 5e-3


@pytest.mark.parametrize("force_lanczos", [False, True])
def test_singular_lumped_mass(monkeypatch, force_lanczos):
    if force_lanczos:
        monkeypatch.setattr(fm, "DENSE_MAX_N", 50)
    lm = lattice_model(300, seed=4, rot_inertia=0.0)
    d = lm.M.diagonal()
    assert np.count_nonzero(d == 0) > lm.n // 2  # rotational DOFs are massless
    modes = direct_modes(lm.K, lm.M, 8)
    # exact reference: static condensation of the massless DOFs
    Kd = lm.K.toarray()
    t, r = np.flatnonzero(d > 0), np.flatnonzero(d == 0)
    Kc = Kd[np.ix_(t, t)] - Kd[np.ix_(t, r)] @ np.linalg.solve(Kd[np.ix_(r, r)], Kd[np.ix_(r, t)])
    ref = np.sqrt(sla.eigh(Kc, np.diag(d[t]), eigvals_only=True, subset_by_index=[0, 7]))
    assert np.allclose(modes.omega_f, ref, rtol=1e-8)
    assert modes.method == ("lanczos" if force_lanczos else "dense")


def test_single_mode():
    lm = lattice_model(300, seed=5)
    i, j = lm.spring_dofs
    modes = fictitious_mass_modes(lm.K, lm.M, None, 1)
    assert modes.phi_f.shape == (lm.n, 1)
    assert np.isclose(modes.omega_f[0], _dense_freqs(lm.K, lm.M, 1)[0], rtol=1e-10)
    model = build_reduced_model(lm.K, lm.M, None, modes, [spring_family("k", lm.n, i, j)], [0.0])
    sol = solve_variations(model, [1.0])
    assert sol.omega_a.shape == (1, 1) and sol.chi_a.shape == (1, 1, 1)
    assert np.isclose(sol.chi_a[0, 0, 0] ** 2 * sol.GM_ba[0, 0, 0], 1.0)


def test_unstable_actual_case_is_reported(plate):
    lm, fam, Mf, modes, model = plate
    v = -0.5 * lm.spring_stiffness  # negative pitch spring: indefinite stiffness
    dK, dM = assemble_variation([fam], [v], lm.n)
    lam_ref = _dense_modes(lm.K + dK, lm.M, 1, shift=1e3)[0][0]
    assert lam_ref < 0
    sol = solve_variations(model, [v])
    assert sol.unstable[0, 0] and sol.flagged[0, 0] and not sol.unstable[0, 1:].any()
    assert sol.omega_a[0, 0] < 0
    assert np.isclose(sol.lambda_a[0, 0], lam_ref, rtol=1e-2)


def test_npz_round_trip(plate, tmp_path):
    lm, fam, Mf, modes, model = plate
    arrays = model.to_arrays()
    assert all(a.dtype != object for a in arrays.values())
    path = tmp_path / "model.npz"
    np.savez(path, **arrays)
    with np.load(path, allow_pickle=False) as d:
        back = ReducedModel.from_arrays(d)
    assert back.family_names.tolist() == ["k_pitch"]
    assert back.fictitious_modes == model.fictitious_modes and back.backend == model.backend
    V = _case_values(lm)
    a, b = solve_variations(model, V, dofs=[3]), solve_variations(back, V, dofs=[3])
    assert np.array_equal(a.omega_a, b.omega_a)
    assert np.array_equal(a.error, b.error)
    assert np.array_equal(a.mode_shapes, b.mode_shapes)
    broken = dict(arrays)
    broken["dK_b"] = broken["dK_b"][:, :-1]
    with pytest.raises(ValueError, match="dK_b"):
        ReducedModel.from_arrays(broken)
    broken = dict(arrays)
    broken["en_H"] = broken["en_H"][:, :-1]
    with pytest.raises(ValueError, match="en_H"):
        ReducedModel.from_arrays(broken)


def test_invalid_inputs_raise_value_error_naming_the_argument(plate):
    lm, fam, Mf, modes, model = plate
    K, M, n = lm.K, lm.M, lm.n
    with pytest.raises(ValueError, match="n_f"):
        fictitious_mass_modes(K, M, Mf, n + 1)
    with pytest.raises(ValueError, match="n_f"):
        fictitious_mass_modes(K, M, Mf, 0)
    with pytest.raises(ValueError, match="Mf"):
        fictitious_mass_modes(K, M, _point_mass(n, 3, -1.0), 4)
    with pytest.raises(ValueError, match="Mf"):
        fictitious_mass_modes(K, M, _point_mass(n + 1, 3, 1.0), 4)
    Kbad = K.copy()
    Kbad.data[0] = np.nan
    with pytest.raises(ValueError, match="K"):
        fictitious_mass_modes(Kbad, M, Mf, 4)
    with pytest.raises(ValueError, match="dof_i"):
        spring_family("k", n, n + 3)
    with pytest.raises(ValueError, match="dofs"):
        solve_variations(model, [1.0], dofs=[n])
    with pytest.raises(ValueError, match="values"):
        solve_variations(model, [np.nan])
    with pytest.raises(ValueError, match="values"):
        solve_variations(model, [[1.0, 2.0]])
    with pytest.raises(ValueError, match="basic_values"):
        build_reduced_model(K, M, Mf, modes, [fam], [np.nan])
    with pytest.raises(ValueError, match="zeta"):
        build_reduced_model(K, M, Mf, modes, [fam], [1.0], zeta=-0.1)
    with pytest.raises(ValueError, match="modes"):
        build_reduced_model(K, M, None, modes, [fam], [1.0])  # modes belong to M + Mf


def test_lattice_is_symmetric_positive_definite_and_deterministic():
    a = lattice_model(600, seed=7)
    b = lattice_model(600, seed=7)
    assert (a.K != b.K).nnz == 0
    Kd = a.K.toarray()
    assert np.array_equal(Kd, Kd.T)
    assert np.linalg.eigvalsh(Kd)[0] > 0
    f = lattice_model(600, seed=7, free_free=True).K.toarray()
    ev = np.linalg.eigvalsh(f)
    assert np.sum(np.abs(ev) < 1e-9 * ev[-1]) == 3  # w, theta_x, theta_y rigid modes


def test_indefinite_mass_is_refused_wherever_its_negative_mode_lies():
    """Positive diagonals but an off-diagonal coupling making M indefinite (negative eigenvalue)."""
    import scipy.linalg as sla

    from app.examples.wing import make_wing_store
    from app.numerics.fm import check_mass_semidefinite

    wing = make_wing_store()
    assert check_mass_semidefinite(wing.M) > 0
    M = wing.M.tolil()
    M[3, 6] = M[6, 3] = 2.0 * np.sqrt(M[3, 3] * M[6, 6])
    M = M.tocsr()
    assert np.all(M.diagonal() > 0) and sla.eigvalsh(M.toarray()).min() < 0  # independent check
    with pytest.raises(ValueError, match="mass: the mass matrix is indefinite"):
        check_mass_semidefinite(M)
    lumped = sp.diags(np.r_[np.ones(5), np.zeros(3)])                       # massless DOFs are fine
    assert check_mass_semidefinite(lumped) >= 0


def test_huge_fictitious_mass_is_reported_as_ill_conditioned():
    # A fictitious mass 1e16 times the structure's pushes one eigenvalue ~16 decades below
    # the others: the dense solver cannot resolve it, and the error names both causes.
    lm = lattice_model(40, seed=4)
    Mf = _point_mass(lm.n, 0, 1e16 * lm.M.diagonal().max())
    with pytest.raises(ValueError, match="singular .* or ill-conditioned"):
        fictitious_mass_modes(lm.K, lm.M, Mf, 6)


def test_basic_case_far_from_the_structure_is_refused():
    """A basic spring 10^13 times the structure's stiffness scale would leave the basic
    transformation (Eqs. 6, 8) with no correct digit of the lowest frequency: refused."""
    from app.examples.wing import make_wing_store

    wing = make_wing_store()
    fam = spring_family("k_theta", wing.n_dof, *wing.spring_dofs, nominal=wing.k_theta)
    Mf = wing.fictitious_mass(2 * wing.properties["store_inertia"])
    modes = fictitious_mass_modes(wing.K, wing.M, Mf, 14)
    with pytest.raises(ValueError, match="basic_values: .*k_theta = 1e\\+16.*significant digits"):
        build_reduced_model(wing.K, wing.M, Mf, modes, [fam], [1e16])
    model = build_reduced_model(wing.K, wing.M, Mf, modes, [fam], [1e4 * wing.k_theta])
    # Queries far from the basic case carry the reduced matrices' round-off in their estimate.
    sol = solve_variations(model, [[wing.k_theta], [1e200]])
    assert not sol.flagged[0, :6].any()
    assert sol.flagged[1].all(), "an overflowing case must be flagged, never reported as fine"


def test_stiffness_only_batch_equals_the_general_mass_reduction(plate):
    # Without mass patterns GM_ba = I; the shortcut must give what the
    # Cholesky reduction of Eq. 23 gives with that identity mass, bit for bit.
    import copy

    lm, fam, Mf, modes, model = plate
    assert not model.has_dM.any()
    V = np.geomspace(0.03, 21.0, 300)[:, None] * lm.spring_stiffness
    fast = solve_variations(model, V)
    general = copy.copy(model)
    general.has_dM = np.ones_like(model.has_dM)  # dM_b stays zero: same structure
    general.energy = None  # its blocks are laid out for the real has_dM
    slow = solve_variations(general, V)
    for name in ("omega_a", "chi_a", "lambda_a"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name)), name


def test_energy_blocks_match_the_explicit_kronecker_form():
    # _blocks applies F to z = [aK kron chi, -lam aM kron chi] of every case
    # and mode in one GEMM; reference: z built explicitly, case by case.
    from app.numerics.fm_estimate import _blocks

    rng = np.random.default_rng(4)
    N, n_f, bK, bM, rows = 7, 5, 3, 2, 11
    F = rng.standard_normal((rows, (bK + bM) * n_f))
    aK, aM = rng.standard_normal((N, bK)), rng.standard_normal((N, bM))
    chi, lam = rng.standard_normal((N, n_f, n_f)), rng.standard_normal((N, n_f))
    ref = np.empty((rows, N, n_f))
    for c in range(N):
        for f in range(n_f):
            z = np.concatenate([np.kron(aK[c], chi[c, :, f]), -lam[c, f] * np.kron(aM[c], chi[c, :, f])])
            ref[:, c, f] = F @ z
    assert np.allclose(_blocks(F, aK, aM, chi, lam), ref, rtol=1e-13, atol=1e-13 * np.abs(ref).max())


def test_nearest_gap_matches_the_all_pairs_minimum():
    # Rows of descending values use their neighbours only; any other row
    # (unsorted, NaN, infinite) the all-pairs form: the numbers must be the same.
    from app.numerics.fm_estimate import _nearest_gap

    rng = np.random.default_rng(5)
    theta = -np.sort(-rng.standard_normal((40, 6)) * 10.0 ** rng.integers(-8, 8, (40, 1)), axis=1)
    theta[3, 2] = theta[3, 3]                                     # a double value: gap 0
    theta[5] = rng.standard_normal(6)                             # not sorted
    theta[7, 1] = np.nan
    theta[9, 0] = np.inf
    theta[11, :2] = np.inf
    with np.errstate(invalid="ignore"):
        ref = np.abs(theta[:, :, None] - theta[:, None, :])
        got = _nearest_gap(theta)
    ref[:, np.arange(6), np.arange(6)] = np.inf
    ref = ref.min(axis=2)
    assert np.array_equal(got, ref, equal_nan=True)
    assert got[3, 2] == got[3, 3] == 0.0
    assert np.array_equal(_nearest_gap(theta[:, :1]), np.full((40, 1), np.inf))


def test_energy_residual_rows_leave_out_only_exact_zero_rows(plate):
    # A spring's dK phi_b has rank one: the norm factor R has rows of exact
    # zeros, which the query product leaves out.
    en = plate[4].energy
    F = en.residual_rows
    zero = ~np.any(en.R != 0, axis=1)
    assert zero.any()
    assert F.shape == (int((~zero).sum()) + en.D.size, en.R.shape[1])
    assert np.array_equal(F[: F.shape[0] - en.D.size], en.R[~zero])
    assert np.array_equal(F[F.shape[0] - en.D.size:], en.H)


@pytest.mark.parametrize("make", ["lattice", "tube"])
def test_error_estimate_bounds_the_error_with_reused_lanczos_factors(make):
    """As the dense-plate bound test, on sparse models whose estimate reuses the Lanczos factors.

    The estimate's shift is then the Lanczos shift (not half the lowest basic
    eigenvalue); it must still never fall below the actual error where that
    is resolvable (1e-7).  On the lattice it stays within 30x above it as in
    the dense test; on the tube (where the estimate of the mode next to the
    strut is ~90x pessimistic with either shift) it must agree within 2x with
    the estimate built from its own factorization at the basic shift.
    """
    from app.examples.meshes import shell_tube

    if make == "lattice":
        lm = lattice_model(2400, seed=1)
        K, M, (i, j), k0 = lm.K, lm.M, lm.spring_dofs, lm.spring_stiffness
        fam = spring_family("k", lm.n, i, j, nominal=k0)
        Mf = _point_mass(lm.n, i, MF_VALUE)
        basic, values = k0, np.geomspace(0.02, 30.0, 7) * k0
    else:
        tube = shell_tube(16, 24)
        K, M, (i, j) = tube.K, tube.M, tube.strut_dofs
        fam = spring_family("k", tube.n, i, j)
        Mf = _point_mass(tube.n, i, 10 * tube.M.diagonal()[i])
        basic, values = 0.0, np.geomspace(1e2, 1e6, 5)  # N/m: a strut from soft to stiff
    n = K.shape[0]
    assert n > fm.DENSE_MAX_N
    modes = fictitious_mass_modes(K, M, Mf, N_F)
    model = build_reduced_model(K, M, Mf, modes, [fam], [basic])
    assert model.energy.sigma == modes.sigma  # the reuse path
    sol = solve_variations(model, values[:, None])
    real = [m for m in range(N_F) if m not in model.fictitious_modes]
    checked = 0
    for r, v in enumerate(values):
        dK, dM = assemble_variation([fam], [v], n)
        w = fm.direct_modes(K + dK, M + dM, N_F).omega_f
        el = [m for m in real if w[m] > 0][:4]  # the lowest elastic ones, as in the dense test
        err = np.abs(sol.omega_a[r, el] / w[el] - 1)
        est = sol.error[r, el]
        big = err > 1e-7
        checked += int(big.sum())
        assert np.all(est[big] >= err[big]), (v, est, err)
        if make == "lattice":
            assert np.all(est[big] <= 30 * err[big] + 1e-6), (v, est, err)
    assert checked > 0
    if make == "tube":
        own = build_reduced_model(K, M, Mf, fictitious_mass_modes(K, M, Mf, N_F, keep_factorization=False),
                                  [fam], [basic])
        assert own.energy.sigma != model.energy.sigma
        e_own = solve_variations(own, values[:, None]).error[:, real]
        e = sol.error[:, real]
        sig = e_own > 1e-6
        assert sig.any() and np.all((e[sig] > 0.5 * e_own[sig]) & (e[sig] < 2 * e_own[sig]))


def test_normalize_signs_makes_the_first_largest_entry_of_each_column_positive():
    # Reference: the sign of the first entry of largest magnitude (argmax), on
    # small integers so that columns with +m and -m (ties) and zeros are common.
    from app.numerics.fm import _normalize_signs

    rng = np.random.default_rng(6)
    for shape in [(40, 5, 4), (6, 6), (1, 1), (3, 2, 5, 4)]:
        V = rng.integers(-3, 4, shape).astype(float)
        idx = np.argmax(np.abs(V), axis=-2)
        pick = np.take_along_axis(V, idx[..., None, :], axis=-2)
        ref = V * np.where(pick < 0, -1.0, 1.0)
        assert np.array_equal(_normalize_signs(V), ref), shape
