"""Sparse factorization backends against direct residual checks."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from app.numerics import factor
from app.numerics.factor import available_backends, factorize, shift_invert_operator


def _spd(n: int, seed: int) -> sp.csr_matrix:
    rng = np.random.default_rng(seed)
    A = sp.random(n, n, density=5.0 / n, random_state=rng, format="csr")
    A = A + A.T
    # strict diagonal dominance -> symmetric positive definite
    d = np.asarray(abs(A).sum(axis=1)).ravel() + 1.0
    return (A + sp.diags(d)).tocsr()


def _relres(A, x, b) -> float:
    return float(np.linalg.norm(A @ x - b) / np.linalg.norm(b))


def test_splu_always_available():
    assert "splu" in available_backends()
    assert available_backends()[-1] == "splu"


@pytest.mark.parametrize("backend", available_backends())
@pytest.mark.parametrize("positive_definite", [False, True])
def test_backend_solves_spd(backend, positive_definite):
    A = _spd(3000, seed=1)
    rng = np.random.default_rng(2)
    if backend == "cholmod" and not positive_definite:
        # Cholesky only: refusing an undeclared matrix beats an unstable LDL^T
        with pytest.raises(ValueError, match="positive definite"):
            factorize(A, backend=backend, positive_definite=False)
        return
    f = factorize(A, backend=backend, positive_definite=positive_definite)
    assert f.backend == backend
    b = rng.standard_normal(A.shape[0])
    B = rng.standard_normal((A.shape[0], 4))
    # backward-stable direct solve of a well-conditioned SPD system
    assert _relres(A, f.solve(b), b) < 1e-10
    X = f.solve(B)
    assert X.shape == B.shape
    assert _relres(A, X, B) < 1e-10
    assert np.allclose(f.solve(b), f.solve(b), rtol=1e-13, atol=0)
    assert f.n_solves == 1 + 4 + 2


@pytest.mark.parametrize("backend", available_backends())
def test_solves_do_not_refactorize(backend, monkeypatch):
    A = _spd(500, seed=10)
    f = factorize(A, backend=backend, positive_definite=backend == "cholmod")
    events = []
    if backend == "cholmod":
        monkeypatch.setattr(factor, "_cholmod_class", lambda: events.append("cholmod"))
        expected = []
    elif backend == "pardiso":
        real_call = f._call
        monkeypatch.setattr(f, "_call", lambda phase, b: (events.append(phase), real_call(phase, b))[1])
        expected = [33] * 5  # PARDISO phase 33 = solve only (12/13 would refactorize)
    else:
        monkeypatch.setattr(factor.spla, "splu", lambda *a, **k: events.append("splu"))
        expected = []
    b = np.ones(500)
    for _ in range(5):
        assert _relres(A, f.solve(b), b) < 1e-10
    assert events == expected


@pytest.mark.parametrize("backend", available_backends())
def test_backend_solves_indefinite(backend):
    A = (_spd(1500, seed=3) - 4.0 * sp.identity(1500)).tocsr()
    b = np.random.default_rng(4).standard_normal(1500)
    if backend == "cholmod":
        # even when wrongly declared positive definite, CHOLMOD refuses it
        with pytest.raises(ValueError, match="not positive definite"):
            factorize(A, backend=backend, positive_definite=True)
        return
    x = factorize(A, backend=backend).solve(b)
    # pivoted LDL^T / LU of a moderately conditioned indefinite matrix
    assert _relres(A, x, b) < 1e-8


@pytest.mark.parametrize("backend", available_backends())
def test_two_factorizations_are_independent(backend):
    # pypardiso's module-level solver is global state; each factorization
    # must own its handle, so an older one still solves its own matrix.
    A1 = _spd(800, seed=5)
    A2 = (_spd(800, seed=6) * 3.0).tocsr()
    b = np.ones(800)
    f1 = factorize(A1, backend=backend, positive_definite=True)
    f2 = factorize(A2, backend=backend, positive_definite=True)
    assert _relres(A1, f1.solve(b), b) < 1e-10
    assert _relres(A2, f2.solve(b), b) < 1e-10
    f2.close()
    assert _relres(A1, f1.solve(b), b) < 1e-10


def test_auto_falls_back_to_splu(monkeypatch):
    monkeypatch.setattr(factor, "_pardiso_class", lambda: None)
    monkeypatch.setattr(factor, "_cholmod_class", lambda: None)
    assert available_backends() == ["splu"]
    A = _spd(200, seed=7)
    f = factorize(A, backend="auto")
    assert f.backend == "splu"
    b = np.arange(200.0)
    assert _relres(A, f.solve(b), b) < 1e-10
    with pytest.raises(ValueError, match="backend"):
        factorize(A, backend="pardiso")


def test_auto_prefers_pardiso_when_present():
    A = _spd(100, seed=8)
    assert factorize(A).backend == available_backends()[0]


@pytest.mark.skipif("cholmod" not in available_backends(), reason="sksparse-minimal not installed")
def test_auto_uses_cholmod_only_for_positive_definite(monkeypatch):
    monkeypatch.setattr(factor, "_pardiso_class", lambda: None)
    assert available_backends() == ["cholmod", "splu"]
    A = _spd(300, seed=11)
    assert factorize(A, positive_definite=True).backend == "cholmod"
    assert factorize(A).backend == "splu"


def test_shift_invert_operator():
    n = 400
    K = sp.diags(np.arange(1.0, n + 1.0)).tocsr()
    M = sp.diags(np.full(n, 2.0)).tocsr()
    op = shift_invert_operator(K, M, -0.5)
    x = np.random.default_rng(9).standard_normal(n)
    # (K - sigma M)^-1 of a diagonal pencil is elementwise
    expected = x / (np.arange(1.0, n + 1.0) + 1.0)
    assert np.allclose(op @ x, expected, rtol=1e-12, atol=0)
    assert np.allclose(op.matmat(np.stack([x, 2 * x], axis=1))[:, 1], 2 * expected, rtol=1e-12)


@pytest.mark.parametrize("backend", available_backends())
def test_singular_or_bad_input_raises(backend):
    pd = backend == "cholmod"
    with pytest.raises(ValueError, match="A"):
        factorize(sp.csr_matrix(np.ones((2, 3))), backend=backend, positive_definite=pd)
    bad = sp.csr_matrix(np.array([[1.0, np.nan], [np.nan, 1.0]]))
    with pytest.raises(ValueError, match="NaN"):
        factorize(bad, backend=backend, positive_definite=pd)
    with pytest.raises(ValueError, match="backend"):
        factorize(_spd(10, 1), backend="umfpack")
    f = factorize(_spd(10, 1), backend=backend, positive_definite=True)
    with pytest.raises(ValueError, match="b"):
        f.solve(np.ones(11))


def _mesh_cases():
    from app.examples.meshes import hex_brick, shell_tube

    # just above the dense limit of fictitious_mass_modes, so Lanczos runs
    return [("shell", shell_tube(16, 24)), ("brick", hex_brick(9))]


@pytest.mark.parametrize("backend", [b for b in available_backends() if b != "splu"])
@pytest.mark.parametrize("case", range(2), ids=["shell", "brick"])
def test_backends_give_superlu_modes_on_fe_meshes(backend, case):
    """Same Lanczos modes from every backend as from SuperLU (free-free, singular M).

    The tube has massless rotations (singular ``M``) and six rigid-body
    modes: the negative default shift keeps ``K - sigma M`` definite.
    Frequencies agree to 1e-9 relative (both are exact factorizations; ARPACK
    at machine precision), and the span of every cluster of modes below the
    last one agrees to 1e-6 (degenerate pairs of the tube are not unique).
    """
    from app.numerics.fm import DENSE_MAX_N, fictitious_mass_modes

    _, m = _mesh_cases()[case]
    assert m.n > DENSE_MAX_N
    i, _ = m.strut_dofs
    Mf = sp.csr_matrix(([5.0 * m.M.diagonal()[i]], ([i], [i])), shape=(m.n, m.n))
    ref = fictitious_mass_modes(m.K, m.M, Mf, 16, backend="splu")
    got = fictitious_mass_modes(m.K, m.M, Mf, 16, backend=backend)
    assert got.backend == backend and ref.backend == "splu"
    assert np.sum(ref.omega_f == 0) == np.sum(got.omega_f == 0) == 6
    el = ref.omega_f > 0
    assert np.allclose(got.omega_f[el], ref.omega_f[el], rtol=1e-9, atol=0)
    assert got.eig_residuals.max() < 1e-8
    B = (m.M + Mf).tocsr()
    gap = ref.omega_f[el] < ref.omega_f[-1] * (1 - 1e-4)
    keep = np.concatenate([np.ones(6, bool), gap])
    Pr, Pg = ref.phi_f[:, keep], got.phi_f[:, keep]
    # Pg lies in span(Pr): B-orthogonal projection residual
    resid = Pg - Pr @ (Pr.T @ (B @ Pg))
    assert np.sqrt(np.max(np.einsum("ij,ij->j", resid, B @ resid))) < 1e-6


def test_lanczos_runs_with_capped_threads(monkeypatch):
    from threadpoolctl import threadpool_info

    from app.examples.meshes import shell_tube
    from app.numerics import fm

    m = shell_tube(16, 24)
    seen = []
    real = factor.Factorization.solve

    def spy(self, b):
        if not seen:
            seen.extend(p["num_threads"] for p in threadpool_info())
        return real(self, b)

    monkeypatch.setattr(factor.Factorization, "solve", spy)
    fm.fictitious_mass_modes(m.K, m.M, None, 8)
    assert seen and max(seen) == fm.LANCZOS_THREADS == 1


@pytest.mark.parametrize("backend", available_backends())
def test_updated_solve_matches_factorizing_the_updated_matrix(backend):
    from app.numerics.factor import updated_solve

    A = _spd(1200, seed=12)
    rng = np.random.default_rng(13)
    rows = rng.choice(1200, 5, replace=False)
    U = np.zeros((1200, 3))
    U[rows] = rng.standard_normal((5, 3))
    c = np.array([-0.4, 2.0, -0.1])  # negative weights, as sigma * Mf with sigma < 0
    A_up = (A + sp.csr_matrix(U * c) @ sp.csr_matrix(U.T)).tocsr()
    X = rng.standard_normal((1200, 4))
    solve = updated_solve(factorize(A, backend=backend, positive_definite=True), U, c)
    # Woodbury is exact: agreement to the direct solves' round-off
    assert _relres(A_up, solve(X), X) < 1e-10
    assert _relres(A_up, solve(X[:, 0]), X[:, 0]) < 1e-10
    with pytest.raises(ValueError, match="c"):
        updated_solve(factorize(A, backend="splu"), U, np.array([1.0, 0.0, 1.0]))


def test_build_reuses_the_lanczos_factorization_for_the_error_estimate(monkeypatch):
    """One factorization per build of a free-free shell (singular M, fictitious mass).

    The estimate's ``(K - sigma M)^-1`` comes from the Lanczos factors of
    ``K - sigma (M + M_f)`` by a Woodbury update; its Gram factor must equal
    the one from a fresh factorization at the same shift.
    """
    from app.examples.meshes import shell_tube
    from app.numerics.fm import build_reduced_model, fictitious_mass_modes
    from app.numerics.fm_estimate import energy_norm
    from app.numerics.variations import spring_family

    m = shell_tube(16, 24)
    i, j = m.strut_dofs
    fam = spring_family("k", m.n, i, j)
    Mf = sp.csr_matrix(([8.0 * m.M.diagonal()[i]], ([i], [i])), shape=(m.n, m.n))
    calls = []
    real = factor.factorize
    monkeypatch.setattr(factor, "factorize", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    modes = fictitious_mass_modes(m.K, m.M, Mf, 14, backend="splu")
    assert calls and modes.method == "lanczos"
    calls.clear()
    model = build_reduced_model(m.K, m.M, Mf, modes, [fam], [0.0])
    assert calls == []  # no second factorization
    assert model.energy.sigma == modes.sigma
    assert modes._kept is None  # released by the build
    fresh = energy_norm(m.K, m.M, model.phi_b, [fam], modes.sigma, backend="splu")
    G_reuse = model.energy.R.T @ model.energy.R
    G_fresh = fresh.R.T @ fresh.R
    assert np.allclose(G_reuse, G_fresh, rtol=1e-7, atol=1e-9 * np.abs(G_fresh).max())
    # without the kept factors the build factorizes K - sigma M itself
    calls.clear()
    modes2 = fictitious_mass_modes(m.K, m.M, Mf, 14, backend="splu", keep_factorization=False)
    calls.clear()
    model2 = build_reduced_model(m.K, m.M, Mf, modes2, [fam], [0.0])
    assert len(calls) == 1
    assert model2.energy.sigma == pytest.approx(-0.5 * model2.omega_b[model2.omega_b > 0].min() ** 2)
    assert np.allclose(model2.omega_b, model.omega_b, rtol=1e-12, atol=0)
