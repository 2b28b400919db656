"""Error estimates of fictitious-mass frequencies in the energy norm (Eqs. 16-23 checked against Eq. 4).

An actual case's reduced eigenpair ``(lam, chi_a)`` of Eq. 23 reconstructs the
full-order mode ``x = phi_b chi_a`` (Eq. 10); ``lam`` is its Rayleigh
quotient, and ``r = (K + dK) x - lam (M + dM) x`` is its residual in Eq. 4.
Measured in the norm of ``B_a^-1`` with ``B_a = K + dK - sigma (M + dM)``
(``sigma < 0``, so ``B_a`` is positive definite even for free-free or
massless-rotation models), the ratio::

    eta = ||r||_{B_a^-1} / ||x||_{B_a},      ||x||_{B_a}^2 = lam - sigma   (Eq. 19)

is dimensionless (work over work: translations and rotations weigh by their
stiffness, whatever the units) and is exactly the relative residual of the
equivalent standard symmetric problem for ``theta = 1 / (lam - sigma)``.
Symmetric perturbation theory then bounds the eigenvalue error:

* ``|theta - theta~| <= theta~ eta`` (first order: an eigenvalue lies that close),
* ``|theta - theta~| <= theta~^2 eta^2 / delta`` (Kato-Temple), ``delta`` the
  distance from ``theta~`` to the rest of the spectrum.

Rayleigh-Ritz errors are of the second kind, so the estimate takes
``delta`` from the case's own spectrum: the nearest other Ritz value, and at
most ``theta~`` itself (the modes the basis leaves out lie above it in
frequency, i.e. near ``theta = 0``).  The estimated eigenvalue error
``d_lam = (lam - sigma) min(eta^2 theta~ / delta, eta)`` is turned into a
relative frequency error ``(sqrt(lam + d_lam) - sqrt(lam)) / omega_ref``
(``omega_ref`` the mode's own frequency, or the lowest elastic one for a
rigid-body mode), plus the round-off that the reduced matrices of Eqs. 16-17
carry when the case is far from the basic one.

Everything a query needs is precomputed at build (:func:`energy_norm`): with
``Y = [K phi_b, dK_p phi_b, ..., M phi_b, dM_p phi_b, ...]`` and ``r = Y z``
(``z`` built from the case's values, ``chi_a`` and ``lam``), the quadratic
form ``r^T B^-1 r = z^T (Y^T B^-1 Y) z`` uses one factorization of the
nominal ``B = K - sigma M``; the variations enter ``B_a`` as low-rank
updates ``U C(v) U^T`` (a spring is rank 1, a concentrated mass rank = its
sites) handled exactly by the Woodbury identity with ``H = U^T B^-1 Y`` and
``S = U^T B^-1 U``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Mapping, Sequence

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

__all__ = ["EnergyNorm", "energy_norm", "frequency_error", "basic_conditioning"]

#: Largest support (DOFs) of one family's pattern represented exactly as a
#: low-rank update of ``B``; a larger pattern is left out of the Woodbury
#: correction (the estimate then uses the nominal norm for it and says so).
LOWRANK_MAX_SUPPORT = 1000
#: Relative size below which an eigenvalue of a pattern block is dropped.
_LOWRANK_RTOL = 1e-12
#: Unit round-off used for the cancellation term of Eqs. 16-17.
_EPS = np.finfo(np.float64).eps
#: Most cases per block of the vectorized estimate: a block's temporaries (about
#: 20 kB per case for n_f = 20 and one spring family) stay in the CPU cache, which
#: makes a large batch faster than blocks of a thousand cases.
_CHUNK = 256
_PREFIX = "en_"


@dataclass(eq=False)
class EnergyNorm:
    """Build-time pieces of the energy-norm residual of a reduced model.

    Attributes
    ----------
    sigma : float
        Shift of ``B = K - sigma M`` (negative).
    R : ndarray, shape (m, m)
        Factor with ``R.T R = Y.T B^-1 Y`` (``Y`` as in the module docstring).
    H : ndarray, shape (r, m)
        ``U.T B^-1 Y`` for the low-rank factors ``U`` of the variations.
    S : ndarray, shape (r, r)
        ``U.T B^-1 U``.
    D : ndarray, shape (r,)
        Eigenvalue of each column of ``U`` per unit of its family's value:
        ``dK_p - sigma dM_p = U_p diag(D_p) U_p.T``.
    family : ndarray of int, shape (r,)
        Family index of each column of ``U``.
    exact : bool
        Every family's pattern is in ``U`` (the norm is that of ``B_a``
        exactly); False when a pattern's support exceeded
        ``LOWRANK_MAX_SUPPORT`` and was left out.
    """

    sigma: float
    R: np.ndarray
    H: np.ndarray
    S: np.ndarray
    D: np.ndarray
    family: np.ndarray
    exact: bool

    @cached_property
    def residual_rows(self) -> np.ndarray:
        """The rows of ``R`` that are not exactly zero, then ``H``: ``F`` with ``F z = [R z; H z]``.

        ``R`` is built from the eigenvalues of ``Y.T B^-1 Y`` clipped at zero,
        so the rank the variations' patterns leave out (a spring's ``dK phi_b``
        has rank one) shows as rows of exact zeros that add nothing to
        ``||R z||``: a query leaves them out of its product.
        """
        R = self.R[np.any(self.R != 0, axis=1)]
        return np.concatenate([R, self.H]) if self.D.size else R

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays (keys prefixed ``en_``) for the model's blob."""
        return {
            _PREFIX + "sigma": np.array(float(self.sigma)),
            _PREFIX + "R": np.ascontiguousarray(self.R, dtype=np.float64),
            _PREFIX + "H": np.ascontiguousarray(self.H, dtype=np.float64),
            _PREFIX + "S": np.ascontiguousarray(self.S, dtype=np.float64),
            _PREFIX + "D": np.asarray(self.D, dtype=np.float64),
            _PREFIX + "family": np.asarray(self.family, dtype=np.int64),
            _PREFIX + "exact": np.array(bool(self.exact)),
        }

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray], m: int, P: int) -> "EnergyNorm | None":
        """The estimator stored by :meth:`to_arrays`, or None when the arrays hold none.

        Raises
        ------
        ValueError
            Inconsistent shapes or non-finite values (the message names the key).
        """
        if _PREFIX + "R" not in d:
            return None
        a = {k: np.asarray(d[_PREFIX + k]) for k in ("sigma", "R", "H", "S", "D", "family", "exact")}
        for k in ("sigma", "R", "H", "S", "D"):
            if a[k].dtype.kind not in "fiu" or not np.all(np.isfinite(a[k])):
                raise ValueError(f"{_PREFIX}{k}: expected finite real values")
        r = a["D"].size
        expect = {"R": (m, m), "H": (r, m), "S": (r, r), "family": (r,)}
        for k, shape in expect.items():
            if a[k].shape != shape:
                raise ValueError(f"{_PREFIX}{k}: expected shape {shape}, got {a[k].shape}")
        fam = a["family"].astype(np.int64)
        if fam.size and (fam.min() < 0 or fam.max() >= P):
            raise ValueError(f"{_PREFIX}family: index out of range")
        if not float(a["sigma"]) < 0:
            raise ValueError(f"{_PREFIX}sigma: the shift must be negative")
        return cls(sigma=float(a["sigma"]), R=a["R"].astype(float), H=a["H"].astype(float),
                   S=a["S"].astype(float), D=a["D"].astype(float), family=fam, exact=bool(a["exact"]))


def _lowrank(dK: sp.csr_matrix | None, dM: sp.csr_matrix | None, sigma: float, n: int):
    """``U, D`` with ``dK - sigma dM = U diag(D) U.T`` on the pattern's support, or None if too wide."""
    A = sp.csr_matrix((n, n))
    if dK is not None:
        A = A + dK
    if dM is not None:
        A = A - sigma * dM
    A = sp.csr_matrix(A)
    A.eliminate_zeros()
    if A.nnz == 0:
        return np.zeros((n, 0)), np.zeros(0)
    support = np.unique(np.concatenate([A.indices, np.repeat(np.arange(n), np.diff(A.indptr))]))
    if support.size > LOWRANK_MAX_SUPPORT:
        return None
    block = A[support][:, support].toarray()
    d, V = np.linalg.eigh(0.5 * (block + block.T))
    keep = np.abs(d) > _LOWRANK_RTOL * max(np.abs(d).max(), 1e-300)
    U = np.zeros((n, int(keep.sum())))
    U[support] = V[:, keep]
    return U, d[keep]


def _solver(B: sp.csr_matrix, backend: str, on_progress=None):  # noqa: ANN001
    """``B^-1`` applied to a block of columns: dense Cholesky for small models, else a sparse factorization."""
    n = B.shape[0]
    if n <= 2000:
        c = sla.cho_factor(B.toarray(), lower=False, check_finite=False)
        return lambda X: sla.cho_solve(c, X, check_finite=False)
    from app.numerics.factor import factorize

    fac = factorize(B, backend=backend, positive_definite=True, on_progress=on_progress)
    return fac.solve


def energy_norm(K, M, phi_b: np.ndarray, families: Sequence, sigma: float, *, backend: str = "auto",
                solve=None, on_progress=None) -> EnergyNorm:  # noqa: ANN001
    """Precompute the energy-norm residual pieces of a reduced model (build time).

    Parameters
    ----------
    K, M : scipy.sparse matrix, shape (n, n)
        Nominal stiffness and mass (no fictitious masses).
    phi_b : ndarray, shape (n, n_f)
        Basic modes (Eq. 10).
    families : sequence of VariationFamily
        The model's variation families, in query column order.
    sigma : float
        Negative shift; ``K - sigma M`` must be positive definite.
    backend : str
        Sparse factorization backend (:func:`app.numerics.factor.factorize`).
    solve : callable, optional
        ``X -> (K - sigma M)^-1 X`` if the caller already has one.
    on_progress : callable, optional
        Reports the start and end of the sparse factorization of
        ``K - sigma M`` when one is needed (:func:`app.numerics.factor.factorize`).

    Returns
    -------
    EnergyNorm

    Raises
    ------
    ValueError
        ``sigma`` not negative, or ``K - sigma M`` not positive definite.

    Examples
    --------
    >>> import scipy.sparse as sp, numpy as np
    >>> from app.numerics.variations import spring_family
    >>> K = sp.diags([[-1.0] * 3, [2.0] * 4, [-1.0] * 3], [-1, 0, 1]).tocsr()
    >>> M = sp.identity(4, format="csr")
    >>> phi = np.linalg.eigh(K.toarray())[1][:, :2]
    >>> en = energy_norm(K, M, phi, [spring_family("k", 4, 3)], -0.1)
    >>> en.R.shape, en.D.tolist()
    ((8, 8), [1.0])
    """
    if not (np.isfinite(sigma) and sigma < 0):
        raise ValueError(f"sigma: must be a negative number, got {sigma!r}")
    K = sp.csr_matrix(K)
    M = sp.csr_matrix(M)
    n, n_f = phi_b.shape
    B = (K - sigma * M).tocsr()
    if solve is None:
        try:
            solve = _solver(B, backend, on_progress)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ValueError(f"K - sigma M is not positive definite ({exc})") from None
    blocks = [K] + [f.dK for f in families if f.dK is not None] + [M] + [f.dM for f in families if f.dM is not None]
    Y = np.empty((n, n_f * len(blocks)))
    for b, A in enumerate(blocks):
        Y[:, b * n_f:(b + 1) * n_f] = A @ phi_b
    Z = np.asarray(solve(Y))
    G = Y.T @ Z
    G = 0.5 * (G + G.T)
    # Columns differ by orders of magnitude (stiffness vs mass blocks, low vs high modes):
    # factor the unit-diagonal scaling so small residuals keep their relative accuracy.
    d = np.sqrt(np.maximum(np.diag(G), 1e-300))
    ev, Q = np.linalg.eigh(G / np.outer(d, d))
    R = (Q * np.sqrt(np.maximum(ev, 0.0))).T * d[None, :]

    Us, Ds, fam = [], [], []
    exact = True
    for p, f in enumerate(families):
        lr = _lowrank(f.dK, f.dM, sigma, n)
        if lr is None:
            exact = False
            continue
        Us.append(lr[0])
        Ds.append(lr[1])
        fam += [p] * lr[1].size
    U = np.concatenate(Us, axis=1) if Us else np.zeros((n, 0))
    if U.shape[1]:
        BU = np.asarray(solve(U))
        H = BU.T @ Y
        S = U.T @ BU
        S = 0.5 * (S + S.T)
    else:
        H = np.zeros((0, Y.shape[1]))
        S = np.zeros((0, 0))
    D = np.concatenate(Ds) if Ds else np.zeros(0)
    return EnergyNorm(sigma=float(sigma), R=R, H=H, S=S, D=D, family=np.asarray(fam, dtype=np.int64), exact=exact)


def _blocks(F: np.ndarray, aK: np.ndarray, aM: np.ndarray, chi: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """``F z`` for every case and mode, shape (rows, N, n_f), with ``z = [aK kron chi, -lam aM kron chi]``."""
    rows = F.shape[0]
    N, n_f = lam.shape
    bK, bM = aK.shape[1], aM.shape[1]
    # The case weights aK, -lam aM scale columns of chi, so they are applied
    # to the small stacked right-hand side and all blocks go through one GEMM
    # (rows, (bK + bM) n_f) @ ((bK + bM) n_f, N n_f).
    X = np.swapaxes(chi, 0, 1)                                     # (n_f, N, n_f)
    Z = np.empty((bK + bM, n_f, N, n_f))
    for b in range(bK):
        np.multiply(X, aK[None, :, b, None], out=Z[b])
    lam_M = -lam[None]                                             # (1, N, n_f)
    for b in range(bM):
        np.multiply(X, aM[None, :, b, None] * lam_M, out=Z[bK + b])
    return (F @ Z.reshape((bK + bM) * n_f, N * n_f)).reshape(rows, N, n_f)


def _nearest_gap(theta: np.ndarray) -> np.ndarray:
    """Distance from every value of each row of ``theta`` to the nearest other one (inf if none).

    A row in descending order (``theta`` of ascending eigenvalues) needs only
    its neighbours, and gives the same numbers as the all-pairs minimum; any
    other row (negative shifted eigenvalues, NaN) takes the all-pairs form.
    """
    N, n_f = theta.shape
    gap = np.full((N, n_f), np.inf)
    if n_f < 2:
        return gap
    d = theta[:, :-1] - theta[:, 1:]
    gap[:, 1:] = d
    np.minimum(gap[:, :-1], d, out=gap[:, :-1])
    other = ~(d >= 0).all(axis=1)
    if other.any():
        t = theta[other]
        g = np.abs(t[:, :, None] - t[:, None, :])
        g[:, np.arange(n_f), np.arange(n_f)] = np.inf
        gap[other] = g.min(axis=2)
    return gap


def frequency_error(en: EnergyNorm, a: np.ndarray, has_dK: np.ndarray, has_dM: np.ndarray,
                    chi: np.ndarray, lam: np.ndarray, cancel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Estimated relative frequency error of every mode of every case.

    Parameters
    ----------
    en : EnergyNorm
        Build-time pieces (:func:`energy_norm`).
    a : ndarray, shape (N, P)
        Case values relative to the nominal structure, ``v - nominal``.
    has_dK, has_dM : ndarray of bool, shape (P,)
        Which families have stiffness / mass patterns.
    chi : ndarray, shape (N, n_f, n_f)
        Eigenvectors of Eq. 23 normalized by Eq. 19.
    lam : ndarray, shape (N, n_f)
        Eigenvalues ``omega**2`` of Eq. 23 (ascending per case).
    cancel : ndarray, shape (N, n_f)
        Absolute eigenvalue round-off of the reduced matrices (Eqs. 16-17), added to the estimate.

    Returns
    -------
    error : ndarray, shape (N, n_f)
        Estimated ``|omega - omega~| / omega_ref`` (NaN where it cannot be formed).
    eta : ndarray, shape (N, n_f)
        Relative residual in the energy norm (see the module docstring).
    """
    N, n_f = lam.shape
    aK = np.concatenate([np.ones((N, 1)), a[:, has_dK]], axis=1)
    aM = np.concatenate([np.ones((N, 1)), a[:, has_dM]], axis=1)
    err = np.empty((N, n_f))
    eta = np.empty((N, n_f))
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        _estimate_chunks(en, a, aK, aM, chi, lam, cancel, err, eta)
    bad = ~np.isfinite(err) | ~np.isfinite(lam)
    err[bad] = np.nan
    return err, eta


def _estimate_chunks(en, a, aK, aM, chi, lam, cancel, err, eta) -> None:  # noqa: ANN001
    """The body of :func:`frequency_error`, block by block (overflowing cases become NaN)."""
    N, n_f = lam.shape
    sigma = en.sigma
    RH = en.residual_rows                 # R z and H z of a case and mode come out of one GEMM
    r = en.D.size
    m = RH.shape[0] - r
    blocks = max(1, -(-N // _CHUNK))
    step = max(1, -(-N // blocks))                        # equal blocks of at most _CHUNK cases
    for s in range(0, N, step):
        e = slice(s, min(N, s + step))
        F = _blocks(RH, aK[e], aM[e], chi[e], lam[e])                                 # (m + r, nb, n_f)
        quad = np.einsum("mnf,mnf->nf", F[:m], F[:m])
        if r:
            w = np.moveaxis(F[m:], 0, 1)                                              # (nb, r, n_f)
            c = a[e][:, en.family] * en.D[None, :]                                    # (nb, r)
            if r == 1:                                                                # one spring: a division
                X = (c[:, :, None] * w) / (1.0 + c[:, :, None] * en.S[None])
            else:
                A = np.eye(r)[None] + c[:, :, None] * en.S[None]                      # I + C S
                X = np.linalg.solve(A, c[:, :, None] * w)
            quad = quad - np.einsum("nrf,nrf->nf", w, X)
        mu = lam[e] - sigma
        et = np.sqrt(np.maximum(quad, 0.0) / mu)
        theta = 1.0 / mu
        delta = np.minimum(theta, _nearest_gap(theta))
        rel_mu = np.minimum(et**2 * theta / delta, et)
        d_lam = mu * rel_mu + cancel[e]
        lam_pos = np.maximum(lam[e], 0.0)
        omega = np.sqrt(lam_pos)
        elastic = lam_pos > 1e-8 * np.maximum(lam_pos.max(axis=1, keepdims=True), 1e-300)
        low = np.where(elastic, omega, np.inf).min(axis=1, keepdims=True)
        ref = np.where(elastic, omega, np.where(np.isfinite(low), low, np.nan))
        err[e] = (np.sqrt(lam_pos + d_lam) - omega) / ref
        eta[e] = et


def basic_conditioning(GK_fb: np.ndarray, lam_f: np.ndarray) -> float:
    """Digits lost by the basic transformation: ``n eps ||GK_fb|| / (lowest elastic omega_f**2)``.

    A basic case far stiffer than the structure (a spring value many orders
    above the nominal) makes ``GK_fb`` of Eq. 6 huge next to the structure's
    own frequencies; the eigenvalues of Eq. 6 then carry an absolute error of
    about ``n eps ||GK_fb||``.  The return value is that error relative to the
    lowest elastic fictitious-mass eigenvalue (Eq. 3), the scale of the
    frequencies of interest (1e-16 is perfect, 1 means no digit is left).
    """
    lam = np.asarray(lam_f, dtype=float)
    scale = float(np.abs(GK_fb).max()) if GK_fb.size else 0.0
    elastic = lam[lam > 1e-10 * max(float(lam.max()), 1e-300)] if lam.size else lam
    if not elastic.size:
        return 0.0
    return _EPS * scale * GK_fb.shape[0] / float(elastic.min())
