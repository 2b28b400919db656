"""First-order perturbation of flutter points and natural frequencies: sensitivities and error estimates.

Flutter points
--------------
A crossing of the imaginary axis at ``s = i omega`` and dynamic pressure
``q`` is a root of the flutter matrix of Eq. 14 on the axis (aerodynamics on
the left-hand side, the package's sign)::

    F(omega, q) x = 0,   F = -omega^2 GM + i omega GB + GK + q Q(ik),   k = omega b / V

with ``b`` the reference semichord and ``V`` the fixed airspeed
(non-matched) or ``V = sqrt(2 q / rho)`` (matched, so ``k`` moves with
``q``).  ``Q`` is the Eq. 13 approximation for the state-space model (the
Eq. 14 eigenvalues are exactly the roots of this matrix with the lag states
eliminated) or the interpolated table for p-k.  A perturbation ``dF`` of
the matrices keeps the point on the axis when ``(dq, d omega)`` solve the
first-order condition with the left and right null vectors ``y, x`` of
``F``::

    y^H (F_q dq + F_omega d omega + dF) x = 0

(one complex equation, two real unknowns: :class:`FlutterPerturbation`).
With ``dF = -omega^2 dGM/dp + i omega dGB/dp + dGK/dp`` this gives the
design sensitivities ``dq_F/dp, d omega_F/dp`` (Eqs. 16, 17, 21 on the
reduced model); with ``dF`` an estimated model error it gives an estimated
error of ``q_F`` (:func:`flutter_error`).  Divergence (``omega = 0``,
``x, y`` real) keeps ``omega = 0``: ``dq = -y^T dF x / y^T Q(0) x``.

Natural frequencies
-------------------
For Eq. 23 with ``chi^T GM_ba chi = 1`` (Eq. 19):
``d lambda / dp = chi^T (dGK/dp - lambda dGM/dp) chi`` and
``d omega / dp = (d lambda / dp) / (2 omega)`` (:func:`frequency_sensitivity`).

Units: ``q`` in the model's pressure unit, ``omega`` in rad/s, derivatives
per unit of the variation parameter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = [
    "FlutterPerturbation",
    "flutter_error",
    "flutter_perturbation",
    "frequency_sensitivity",
    "rfa_on_axis",
    "structural_error_matrix",
    "table_on_axis",
]

Aero = Callable[[float], tuple[np.ndarray, np.ndarray]]


def rfa_on_axis(rfa, n: int) -> Aero:
    """``k -> (Q~(ik), dQ~/dk)`` of an Eq. 13 approximation, structural block (first ``n`` rows/columns).

    ``Q~(s) = A0 + A1 s + A2 s^2 + D (s I - R)^-1 E s`` at ``s = ik``, so
    ``dQ~/dk = i (A1 + 2 A2 s + D [(s - R)^-1 - s (s - R)^-2] E)``.
    """
    A0, A1, A2 = (np.asarray(getattr(rfa, a))[:n, :n] for a in ("A0", "A1", "A2"))
    D = np.asarray(rfa.D)[:n]
    E = np.asarray(rfa.E)[:, :n]
    R = np.asarray(rfa.R, dtype=float).ravel()

    def aero(k: float):
        s = 1j * float(k)
        g = 1.0 / (s - R)
        Q = A0 + A1 * s + A2 * s * s + (D * (g * s)) @ E
        dQ = 1j * (A1 + 2.0 * A2 * s + (D * (g - s * g * g)) @ E)
        return Q, dQ

    return aero


def table_on_axis(k_tab, Q_tab, n: int) -> Aero:
    """``k -> (Q(ik), dQ/dk)`` of the tabulated GAFs by the p-k method's cubic spline (clamped to the table)."""
    from app.numerics.stability.pk import _Gaf

    gaf = _Gaf(k_tab, Q_tab, n)

    def aero(k: float):
        Q, dQ = gaf.eval(np.array([float(k)]))
        return Q[0], dQ[0]

    return aero


@dataclass(frozen=True)
class FlutterPerturbation:
    """First-order response of one crossing ``(q, omega)`` to a perturbation ``dF`` of the flutter matrix.

    Attributes
    ----------
    q, omega : float
        The crossing (``omega = 0`` for divergence).
    x, y : ndarray, complex, shape (n,)
        Right and left null vectors of ``F(omega, q)`` (``F x = 0``, ``y^H F = 0``).
    a_q, a_omega : complex
        ``y^H F_q x`` and ``y^H F_omega x``.
    residual : float
        Smallest over largest singular value of ``F`` at the crossing (how
        exactly the given point is a root).
    """

    q: float
    omega: float
    x: np.ndarray
    y: np.ndarray
    a_q: complex
    a_omega: complex
    residual: float

    def response(self, dF) -> tuple[np.ndarray, np.ndarray]:
        """``(dq, d omega)`` for perturbations ``dF`` of shape (..., n, n) (batched)."""
        dF = np.asarray(dF)
        rhs = -np.einsum("i,...ij,j->...", self.y.conj(), dF, self.x)
        if self.omega == 0.0:
            return rhs.real / self.a_q.real, np.zeros(rhs.shape)
        M = np.array([[self.a_q.real, self.a_omega.real], [self.a_q.imag, self.a_omega.imag]])
        sol = np.linalg.solve(M, np.stack([rhs.real, rhs.imag]).reshape(2, -1))
        return sol[0].reshape(rhs.shape), sol[1].reshape(rhs.shape)


def flutter_perturbation(GM, GB, GK, aero: Aero, b: float, q: float, omega: float, *, rho: float | None = None,
                         V: float | None = None) -> FlutterPerturbation:
    """Null vectors and flight-parameter derivatives of the flutter matrix at a crossing.

    Parameters
    ----------
    GM, GB, GK : array_like, shape (n, n)
        Structural matrices of the case (Eqs. 16, 17, 21).
    aero : callable
        ``k -> (Q(ik), dQ/dk)`` (:func:`rfa_on_axis`, :func:`table_on_axis`).
    b : float
        Reference semichord.
    q, omega : float
        The crossing: dynamic pressure and frequency (rad/s, 0 for divergence).
    rho, V : float
        Density (matched conditions, ``V = sqrt(2 q / rho)``) or the fixed airspeed.

    Returns
    -------
    FlutterPerturbation

    Examples
    --------
    >>> import numpy as np
    >>> # GB = 0.02 I: q_F^2 = 0.02^2 (2.5 + d) + 1.5^2 and omega_F^2 = 2.5 + d for GK + d I
    >>> A0 = np.array([[0.0, 1.0], [-1.0, 0.0]]); z = np.zeros((2, 2))
    >>> aero = lambda k: (A0.astype(complex), z.astype(complex))
    >>> q_F = np.sqrt(0.02**2 * 2.5 + 1.5**2)
    >>> p = flutter_perturbation(np.eye(2), 0.02 * np.eye(2), np.diag([1.0, 4.0]), aero, 1.0, q_F, np.sqrt(2.5), V=1.0)
    >>> dq, dw = p.response(np.eye(2))
    >>> bool(np.isclose(dq, 0.02**2 / (2 * q_F))), bool(np.isclose(dw, 0.5 / np.sqrt(2.5)))
    (True, True)
    """
    GM, GB, GK = (np.asarray(a, dtype=float) for a in (GM, GB, GK))
    q, omega = float(q), float(omega)
    if rho is not None:
        V = float(np.sqrt(2.0 * q / float(rho)))
    if V is None or not V > 0:
        raise ValueError("V: a positive airspeed (or rho for matched conditions) is required")
    k = omega * float(b) / V
    Q, dQ = aero(k)
    F = -omega**2 * GM + 1j * omega * GB + GK + q * Q
    u, sv, vh = np.linalg.svd(F)
    x, y = vh[-1].conj(), u[:, -1]
    dk_dq = -0.5 * k / q if (rho is not None and q > 0) else 0.0
    F_q = Q + q * dk_dq * dQ
    F_w = -2.0 * omega * GM + 1j * GB + q * (float(b) / V) * dQ
    a_q = complex(y.conj() @ F_q @ x)
    a_w = complex(y.conj() @ F_w @ x)
    return FlutterPerturbation(q=q, omega=omega, x=x, y=y, a_q=a_q, a_omega=a_w,
                               residual=float(sv[-1] / max(sv[0], 1e-300)))


def structural_error_matrix(GM, chi_a, lambda_a, freq_error) -> np.ndarray:
    """Estimated error ``GK_true - GK_ba`` of the reduced stiffness from the modes' frequency errors.

    The fictitious-mass frequencies are Rayleigh-Ritz values, upper bounds of
    the actual ones: the actual ``lambda_j`` is about ``(omega_j (1 -
    e_j))^2`` with ``e_j`` the estimated relative frequency error
    (:mod:`app.numerics.fm_estimate`).  In basic coordinates, with
    ``chi^T GM chi = I`` (Eq. 19), ``GK = GM chi diag(lambda) chi^T GM``, so the
    stiffness the flutter mode sees is lowered by
    ``GM chi diag(d_lambda) chi^T GM``.  Rigid-body modes (``lambda = 0``) carry none.
    Returns NaN entries when an estimate is missing.
    """
    lam = np.asarray(lambda_a, dtype=float)
    e = np.asarray(freq_error, dtype=float)
    w = np.sqrt(np.maximum(lam, 0.0))
    d_lam = np.where(lam > 0.0, lam - (w * (1.0 - np.minimum(e, 1.0))) ** 2, 0.0)
    G = np.asarray(GM, dtype=float) @ np.asarray(chi_a, dtype=float)
    return -(G * d_lam) @ G.T


def _table_point(GM, GB, GK, aero_table: Aero, b, q, omega, rho, V, max_steps):
    """The flutter point of the same structure on ``aero_table``, by Newton steps from ``(q, omega)``.

    Each step is the first-order response (:class:`FlutterPerturbation`) of
    the current point to the smallest singular value of the table's flutter
    matrix: ``y^H (F_q dq + F_omega d omega) x = -sigma_min``.  The first
    step alone is the first-order eigenvalue perturbation by the mismatch
    ``q (Q_table - Q~)``; the following ones remove its second-order part
    (a flat ``Re s(q)`` at the crossing makes that part large).
    Returns ``(q, omega)`` or ``(nan, nan)`` when the steps do not settle.
    """
    q0, w0 = q, omega
    for _ in range(max_steps):
        p = flutter_perturbation(GM, GB, GK, aero_table, b, q, omega, rho=rho, V=None if rho is not None else V)
        Vq = np.sqrt(2.0 * q / rho) if rho is not None else V
        Q, _ = aero_table(omega * b / Vq)
        F = -omega**2 * GM + 1j * omega * GB + GK + q * Q
        sigma = complex(p.y.conj() @ F @ p.x)
        if omega == 0.0:
            dq, dw = -sigma.real / p.a_q.real, 0.0
        else:
            M = np.array([[p.a_q.real, p.a_omega.real], [p.a_q.imag, p.a_omega.imag]])
            dq, dw = np.linalg.solve(M, [-sigma.real, -sigma.imag])
        if not (np.isfinite(dq) and np.isfinite(dw)) or q + dq <= 0 or abs(dq) > 0.5 * q0 or omega + dw < 0:
            return float("nan"), float("nan")
        q, omega = q + float(dq), omega + float(dw)
        if abs(dq) <= 1e-10 * q and abs(dw) <= 1e-10 * max(w0, 1.0):
            break
    return q, omega


def flutter_error(GM, GB, GK, b: float, q: float, omega: float, *, dGK_structural: np.ndarray,
                  aero_fit: Aero, aero_table: Aero | None = None, rho: float | None = None,
                  V: float | None = None, max_steps: int = 6) -> dict:
    """Estimated relative error of ``q_F`` and ``omega_F`` of a crossing: structural and aerodynamic parts.

    * Structural: the first-order response (left and right flutter
      eigenvectors) to the reduced model's stiffness error
      :func:`structural_error_matrix`, the residual of the fictitious-mass
      modes measured in the energy norm.
    * Aerodynamic (state space only, ``aero_table`` given): the mismatch
      between the Eq. 13 approximation ``aero_fit`` and the interpolated
      table at ``k_F``, taken through the same first-order perturbation
      and refined by Newton steps on the table's flutter matrix
      (:func:`_table_point`), i.e. the p-k point of the same structure
      near the crossing.

    Parameters
    ----------
    GM, GB, GK : ndarray, shape (n, n)
        Structural matrices of the case.
    b, q, omega : float
        Semichord, and the crossing (``omega = 0`` for divergence).
    dGK_structural : ndarray, shape (n, n)
        :func:`structural_error_matrix` of the case.
    aero_fit, aero_table : callable
        ``k -> (Q, dQ/dk)`` of the model the crossing was found on and of
        the tabulated data (None for a p-k crossing: no approximation).
    rho, V : float
        Density (matched) or the fixed airspeed.
    max_steps : int
        Newton steps of the aerodynamic part.

    Returns
    -------
    dict
        ``structural``, ``aerodynamic``: signed estimates of the answer's
        error ``(q - q_true) / q_true`` from each source; ``q``: their
        absolute sum (the estimated ``|q - q_true| / q_true``, NaN when a
        part cannot be formed); ``omega``: the same for ``omega_F`` (NaN for
        divergence).
    """
    pert = flutter_perturbation(GM, GB, GK, aero_fit, b, q, omega, rho=rho, V=V)
    dq_s, dw_s = (float(v) for v in pert.response(dGK_structural))
    dq_a = dw_a = 0.0
    if aero_table is not None:
        q_t, w_t = _table_point(GM, GB, GK, aero_table, b, q, omega, rho, V, max_steps)
        dq_a, dw_a = q_t - q, w_t - omega
    with np.errstate(invalid="ignore", divide="ignore"):
        # Errors of the answer, (q - q_true) / q_true with q_true = q + dq.
        rq_s, rq_a = -dq_s / (q + dq_s), -dq_a / (q + dq_a)
        rw = (abs(dw_s) + abs(dw_a)) / omega if omega > 0 else float("nan")
    return {"structural": float(rq_s), "aerodynamic": float(rq_a), "q": float(abs(rq_s) + abs(rq_a)),
            "omega": float(rw)}


def frequency_sensitivity(chi_a, lambda_a, dGM, dGK) -> np.ndarray:
    """``d omega_j / dp`` of Eq. 23 for every case, mode and parameter.

    Parameters
    ----------
    chi_a : ndarray, shape (N, n_f, n_f)
        Eigenvectors with ``chi^T GM_ba chi = I`` (Eq. 19).
    lambda_a : ndarray, shape (N, n_f)
        Eigenvalues ``omega^2``.
    dGM, dGK : ndarray, shape (P, n_f, n_f)
        Derivatives of ``GM_ba``, ``GK_ba`` per parameter (Eqs. 16, 17: ``dM_pb``, ``dK_pb``).

    Returns
    -------
    ndarray, shape (N, n_f, P)
        rad/s per unit of each parameter (NaN for a rigid-body mode, whose
        frequency is not differentiable at zero).

    Examples
    --------
    >>> import numpy as np
    >>> chi = np.eye(2)[None]; lam = np.array([[1.0, 4.0]])
    >>> dGK = np.array([np.diag([1.0, 0.0])]); dGM = np.zeros((1, 2, 2))
    >>> frequency_sensitivity(chi, lam, dGM, dGK)[0, :, 0].tolist()   # d sqrt(1 + p)/dp = 1/2
    [0.5, 0.0]
    """
    chi = np.asarray(chi_a, dtype=float)
    lam = np.asarray(lambda_a, dtype=float)
    dlam = np.einsum("nij,pik,nkj->njp", chi, np.asarray(dGK), chi) \
        - lam[:, :, None] * np.einsum("nij,pik,nkj->njp", chi, np.asarray(dGM), chi)
    w = np.sqrt(np.maximum(lam, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(w[:, :, None] > 0, dlam / (2.0 * w[:, :, None]), np.nan)
