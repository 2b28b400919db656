"""First-order perturbation of closed-loop crossings: design sensitivities and error estimates.

A closed-loop crossing is an eigenvalue ``lambda = i omega`` (divergence:
``lambda = 0``) of the closed-loop state matrix
``A_cl(q; GM, GB, GK, M_c, K)``: Eq. 14 with the lag states of the Eq. 13
approximation, in series with the actuators, the loop closed through the
law (:mod:`.loop`, states ``[xi, xi', x_a, x_act, x_c]``).  With the right
and left eigenvectors ``A x = lambda x``, ``y^H A = lambda y^H``, a
perturbation ``dA`` moves the root by::

    d lambda = y^H dA x / y^H x

and the flight path (fixed ``V`` non-matched, fixed ``rho`` matched, so
``V = sqrt(2 q / rho)``) by ``lambda_q = y^H A_q x / y^H x`` per unit of
``q``.  Keeping the root on the axis, ``Re(d lambda + lambda_q dq) = 0``::

    dq = -Re(d lambda) / Re(lambda_q),   d omega = Im(d lambda) + Im(lambda_q) dq

(divergence keeps ``omega = 0``).  ``A_cl`` is analytic in every matrix it
is assembled from (sums, products and solves with ``M_bar = GM + c2 A2``),
so the derivative along a real direction of ``GM, GB, GK``, the control
mass coupling ``M_c`` (Eq. 11) or the law's matrices comes from one complex
evaluation of the assembly (complex step, exact to round-off); a complex
direction ``D = Re D + i Im D`` is the same linear map applied to each part.

* Design sensitivities: the directions ``dM_pb, dGB_ba/dp, dK_pb`` of Eqs.
  16, 17 and 21 on the reduced model, ``dM_c/dp`` and a scheduled law's
  ``dK/dp`` (:meth:`ClosedLoopPerturbation.response`).
* Error estimates (:func:`closed_loop_flutter_error`), the open-loop ones
  of :func:`app.numerics.sensitivity.flutter_error` through the closed-loop
  eigenvectors: the structural residual
  (:func:`~app.numerics.sensitivity.structural_error_matrix`) as a ``GK``
  direction, and the mismatch of the Eq. 13 fit against the interpolated
  table at the crossing's ``k``, ``Q(ik) - Q~(ik)`` on the structural rows
  (the structural block ``Q_bb`` and, when given, the control columns
  ``Q_bc`` the loop drives).  At ``s = i omega`` it is a constant added to
  ``A0`` of Eq. 13, in which the assembly is affine; the first-order shift
  is refined by Newton steps to the crossing of the closed loop on the
  table.

Units: ``q`` in the model's pressure unit, ``omega`` in rad/s, derivatives
per unit of the variation parameter.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..sensitivity import Aero, _null_vectors, relative_errors
from ..stability.crossing import _root_at
from ..stability.path import _dcoeffs, _flight_coeffs
from .blocks import _law_arrays
from .loop import (
    _a0_shift,
    _aero_parts,
    _affine_dq,
    _affine_matrix,
    _affine_terms,
    _closed_matrix,
    _command_groups,
    _reduce_actuators,
    _setup_loop,
)

__all__ = ["ClosedLoopPerturbation", "closed_loop_flutter_error", "closed_loop_perturbation"]

#: Relative size of the imaginary part of a complex-step evaluation.
_CS = 1e-20


@dataclass(frozen=True)
class _Assembly:
    """The closed-loop matrix of one case as a function of ``q`` and of the matrices it is built from."""

    system: object
    ctx: dict
    law: tuple
    rho: float | None
    V_fixed: float | None
    groups: tuple | None = None  # the actuator groups ``ctx`` was reduced by (:func:`~.loop._command_groups`)
    full: dict | None = None  # the loop with every actuator state, when ``ctx`` is reduced

    def V(self, q: np.ndarray) -> np.ndarray:
        if self.rho is not None:
            return np.sqrt(2.0 * np.maximum(q, 0.0) / self.rho)
        return np.full(np.shape(q), float(self.V_fixed))

    def keeps(self, dlaw: tuple) -> bool:
        """Whether law directions ``dlaw`` (``(dA_c, dB_c, dC_c, dD_c)``, each (..., P, ...)) leave the
        reduction exact: rows of never-commanded actuators stay zero, followers keep their leader's row."""
        if self.full is None:
            return True
        rows = np.concatenate([np.asarray(dlaw[3]), np.asarray(dlaw[2])], axis=-1)
        for i, g in enumerate(self.groups):
            ref = 0.0 if g < 0 else rows[..., g, :]
            if g != i and not np.all(rows[..., i, :] == ref):
                return False
        return True

    def base(self) -> dict:
        s = self.system
        return {"GM": s.GM, "GB": s.GB, "GK": s.GK, "Mx": self.ctx["Mx"], "law": self.law}

    @cached_property
    def terms(self) -> np.ndarray | None:
        """Affine terms of ``A_cl`` in ``q, c1, V/b`` (:func:`~.loop._affine_terms`): matched flight with
        no actuator feed-through, else None."""
        if self.rho is None:
            return None
        s = self.system
        return _affine_terms(_aero_parts(s), self.ctx, self.law, s.GM, s.GB, s.GK, self.ctx["Mx"],
                             0.5 * self.rho * s.b ** 2)

    @cached_property
    def M_inv(self) -> np.ndarray:
        """``M_bar^-1 = (GM + rho b^2/2 A2)^-1`` of matched flight (Eq. 14), for :meth:`with_mismatch`."""
        s = self.system
        return np.linalg.inv(s.GM + 0.5 * self.rho * s.b ** 2 * s.A2[:, :s.n])

    def with_mismatch(self, q: np.ndarray, dQ: np.ndarray) -> np.ndarray:
        """``A_cl`` at real ``q`` (m,) with ``dQ`` (m, n, c) added to the first ``c`` columns of ``A0``.

        From the affine terms and the exact ``A0`` shift (:func:`~.loop._a0_shift`) where they exist,
        else the full assembly.
        """
        q = np.asarray(q, dtype=float)
        if self.terms is None:
            A0 = np.array(np.broadcast_to(self.system.A0, (q.size,) + self.system.A0.shape), dtype=complex)
            A0[:, :, :dQ.shape[-1]] += dQ
            return self.matrix(q, A0=A0)
        shift = _a0_shift(self.ctx, self.law, self.M_inv, dQ, self.terms.shape[-1])
        return self.matrix(q) + q[:, None, None] * shift

    def matrix(self, q, A0=None, **over) -> np.ndarray:
        """``A_cl`` at real ``q`` (shape ``bs``) with any of ``A0, GM, GB, GK, Mx, law`` replaced (``bs + ...``)."""
        q = np.asarray(q, dtype=float)
        if A0 is None and not over and self.terms is not None:
            c1, _c2, vb = _flight_coeffs(self.rho, self.system.b, q, self.V(q))
            return _affine_matrix(self.terms, q, c1, vb)
        m = self.base() | over
        aero = _aero_parts(self.system)
        if A0 is not None:
            aero = (A0,) + tuple(aero[1:])
        return _closed_matrix(aero, self.ctx, m["law"], m["GM"], m["GB"], m["GK"], m["Mx"],
                              q, *_flight_coeffs(self.rho, self.system.b, q, self.V(q)))

    def d_q(self, q: np.ndarray) -> np.ndarray:
        """``dA_cl/dq`` along the flight path (``q`` shape (m,)): from the affine terms, else by complex step."""
        b, V = self.system.b, self.V(q)
        d1, d2, dv = _dcoeffs(self.rho, b, V)
        if self.terms is not None:
            return _affine_dq(self.terms, d1, dv)
        h = _CS * np.maximum(np.abs(q), 1.0)
        c1, c2, vb = _flight_coeffs(self.rho, b, q, V)
        Z = _closed_matrix(_aero_parts(self.system), self.ctx, self.law, self.system.GM, self.system.GB,
                           self.system.GK, self.ctx["Mx"], q + 1j * h, c1 + 1j * h * d1, c2 + 1j * h * d2,
                           vb + 1j * h * dv)
        return Z.imag / h[:, None, None]

    def directional(self, q: np.ndarray, d: dict) -> np.ndarray:
        """``dA_cl`` along real directions ``d`` (keys of :meth:`base`, each (m, P, ...)), shape (m, P, N, N).

        One complex evaluation with every argument ``X + i h D``, ``h`` small
        enough that the ``O(h^2)`` part is below round-off of the ``O(h)`` one.
        """
        base = self.base()
        flat = lambda k, v: list(v) if k == "law" else [v]  # noqa: E731
        size = lambda a: float(np.max(np.abs(a))) if np.size(a) else 0.0  # noqa: E731
        x_size = max([1.0] + [size(X) for k in d for X in flat(k, base[k])])
        d_size = max([size(D) for k, v in d.items() for D in flat(k, v)] + [1e-300])
        h = _CS * x_size / d_size
        over = {}
        for key, D in d.items():
            if key == "law":
                over[key] = tuple(np.asarray(X, dtype=float) + 1j * h * np.asarray(dX) for X, dX in zip(base[key], D))
            else:
                over[key] = np.asarray(base[key], dtype=float) + 1j * h * np.asarray(D)
        return self.matrix(np.asarray(q, dtype=float)[:, None], **over).imag / h


@dataclass(frozen=True)
class ClosedLoopPerturbation:
    """First-order response of closed-loop crossings to perturbations of the matrices the loop is built from.

    One entry per crossing (leading axis ``m``).

    Attributes
    ----------
    q, omega : ndarray, shape (m,)
        The crossings (``omega = 0`` for divergence).
    lam : ndarray, complex, shape (m,)
        The closed-loop eigenvalue at each crossing.
    x, y : ndarray, complex, shape (m, N)
        Unit right and left eigenvectors.
    lam_q : ndarray, complex, shape (m,)
        ``d lambda / dq`` along the flight path.
    assembly : _Assembly
        The case's closed-loop matrix as a function of ``q`` and of its parts
        (without the actuator states the law cannot excite, whose roots never
        move: the eigenvectors ``x, y`` are those of that matrix).
    sep : ndarray, shape (m,), optional
        Distance from each root to the nearest other root of its matrix.
    """

    q: np.ndarray
    omega: np.ndarray
    lam: np.ndarray
    x: np.ndarray
    y: np.ndarray
    lam_q: np.ndarray
    assembly: _Assembly
    sep: np.ndarray | None = None

    def unreduced(self) -> "ClosedLoopPerturbation":
        """The same crossings on the loop with every actuator state (itself when nothing was left out)."""
        asm = self.assembly
        if asm.full is None:
            return self
        return _perturbation(dataclasses.replace(asm, ctx=asm.full, groups=None, full=None), self.q, self.lam)

    def eigenvalue_shift(self, dA) -> np.ndarray:
        """``y^H dA x / y^H x`` for ``dA`` of shape (m, ..., N, N)."""
        yc = self.y.conj()
        yx = np.einsum("mi,mi->m", yc, self.x)
        num = np.einsum("mi,m...ij,mj->m...", yc, dA, self.x)
        return num / yx.reshape((-1,) + (1,) * (num.ndim - 1))

    def on_axis(self, dlam) -> tuple[np.ndarray, np.ndarray]:
        """``(dq, d omega)`` keeping the root on the axis for eigenvalue shifts ``dlam`` (m, ...)."""
        dlam = np.asarray(dlam, dtype=complex)
        ex = (slice(None),) + (None,) * (dlam.ndim - 1)
        lq = self.lam_q[ex]
        with np.errstate(divide="ignore", invalid="ignore"):
            dq = -dlam.real / lq.real
            dw = np.where((self.omega == 0.0)[ex], 0.0, dlam.imag + lq.imag * dq)
        return dq, dw

    def response(self, *, dGM=None, dGB=None, dGK=None, dM_c=None, dlaw=None) -> tuple[np.ndarray, np.ndarray]:
        """``(dq, d omega)``, each (m, P), for real directions shared by all crossings.

        ``dGM, dGB, dGK`` (P, n, n); ``dM_c`` (P, n, n_c) of the control mass
        coupling; ``dlaw`` the derivatives of the law's ``(A_c, B_c, C_c,
        D_c)``, each (P, ...).  Omitted ones are zero; at least one is given.
        """
        m = self.q.size
        given = {"GM": dGM, "GB": dGB, "GK": dGK}
        d: dict = {k: np.asarray(v, dtype=float) for k, v in given.items() if v is not None}
        if dM_c is not None:
            dM_c = np.asarray(dM_c, dtype=float)
            n_x = self.assembly.ctx["Mx"].shape[1]
            Mx = np.zeros(dM_c.shape[:-1] + (n_x,))
            Mx[..., :dM_c.shape[-1]] = dM_c
            d["Mx"] = Mx
        if dlaw is not None:
            d["law"] = tuple(np.asarray(x, dtype=float) for x in dlaw)
            if not self.assembly.keeps(d["law"]):
                # The law's change commands actuator states the reduced loop leaves out.
                return self.unreduced().response(dGM=dGM, dGB=dGB, dGK=dGK, dM_c=dM_c, dlaw=dlaw)
        if not d:
            raise ValueError("response: give at least one direction")
        P = (d["law"][0] if "law" in d else next(iter(d.values()))).shape[0]
        if P == 0 or m == 0:
            return np.zeros((m, P)), np.zeros((m, P))
        full = {k: (tuple(np.broadcast_to(x, (m,) + x.shape) for x in v) if k == "law"
                    else np.broadcast_to(v, (m,) + v.shape)) for k, v in d.items()}
        dA = self.assembly.directional(self.q, full)
        return self.on_axis(self.eigenvalue_shift(dA))


def closed_loop_perturbation(system, actuators, sensors, law, q, eigenvalue, *, M_cb=None,
                             rho: float | None = None, V: float | None = None,
                             assembly: _Assembly | None = None) -> ClosedLoopPerturbation:
    """Eigenvectors and the flight-path derivative of closed-loop crossings, all at once.

    Parameters
    ----------
    system, actuators, sensors, law, M_cb :
        As in :func:`~app.numerics.control.closed_loop_flutter` (the case the crossings were found on).
    q : array_like, shape (m,)
        Dynamic pressures of the crossings.
    eigenvalue : array_like, complex, shape (m,)
        The crossing roots (``i omega_F``, or about 0 for divergence): the
        closed-loop eigenvalue nearest each is taken.
    rho, V : float
        Density (matched conditions, ``V = sqrt(2 q / rho)``) or the fixed airspeed.
    assembly : optional
        The closed-loop assembly that
        :func:`~app.numerics.control.closed_loop_flutter` kept (``keep=``)
        for the same arguments: used as it is (the loop is not set up again).

    Returns
    -------
    ClosedLoopPerturbation

    Raises
    ------
    ValueError
        As :func:`~app.numerics.control.closed_loop_system`; no flight path given.

    Examples
    --------
    One mode (``GK = 4 + p``) with a displacement sensor and zero gain:
    the crossing ``omega^2 = 4 + p`` of an undamped mode keeps ``q``,
    ``d omega/dp = 1 / (2 omega)``.

    >>> from app.numerics.control import Sensor, actuator, sensor_matrix, static_law
    >>> from app.numerics.statespace import AeroelasticSystem
    >>> z = np.zeros((1, 2))
    >>> s = AeroelasticSystem(np.eye(1), [[0.0]], [[4.0]], [[0.0, 1.0]], z, z, np.zeros((1, 0)),
    ...                       np.zeros((0, 2)), np.zeros(0), b=1.0)
    >>> p = closed_loop_perturbation(s, [actuator([2.0], [1.0, 2.0])], sensor_matrix(np.eye(1), [Sensor((0,))]),
    ...                              static_law([[0.0]]), [1.0], [2j], V=1.0)
    >>> dq, dw = p.response(dGK=np.ones((1, 1, 1)))
    >>> round(float(dw[0, 0]), 6)
    0.25
    """
    if assembly is not None:
        return _perturbation(assembly, q, eigenvalue)
    ctx, law = _setup_loop(system, actuators, sensors, law, M_cb)
    if rho is None and (V is None or not float(V) > 0):
        raise ValueError("V: a positive airspeed (or rho for matched conditions) is required")
    groups = _command_groups(ctx["acts"], _law_arrays(law))
    red, fixed = _reduce_actuators(ctx, groups)
    asm = _Assembly(system, red, _law_arrays(law), None if rho is None else float(rho),
                    None if V is None else float(V), tuple(int(g) for g in groups), ctx if fixed.size else None)
    if not fixed.size:
        asm = dataclasses.replace(asm, groups=None)
    return _perturbation(asm, q, eigenvalue)


def _perturbation(asm: _Assembly, q, eigenvalue) -> ClosedLoopPerturbation:
    """:func:`closed_loop_perturbation` on the assembly ``asm``."""
    q = np.atleast_1d(np.asarray(q, dtype=float))
    guess = np.atleast_1d(np.asarray(eigenvalue, dtype=complex))
    if q.size == 0:
        e = np.zeros((0, 0), complex)
        return ClosedLoopPerturbation(q, np.zeros(0), np.zeros(0, complex), e, e, np.zeros(0, complex), asm)
    A = asm.matrix(q)
    w = np.linalg.eigvals(A)
    lam = _nearest(w, guess)
    N = A.shape[-1]
    x, y = _null_vectors(A - lam[:, None, None] * np.eye(N))
    omega = np.abs(lam.imag)
    # Distance to the nearest other root, which bounds how far a root may be continued (_table_point).
    d = np.abs(w - lam[:, None])
    d[np.arange(q.size), d.argmin(axis=1)] = np.inf
    pert = ClosedLoopPerturbation(q, omega, lam, x, y, np.zeros(q.size, complex), asm, d.min(axis=1))
    return dataclasses.replace(pert, lam_q=pert.eigenvalue_shift(asm.d_q(q)))


def _nearest(w: np.ndarray, guess: np.ndarray) -> np.ndarray:
    """Per row, the eigenvalue of ``w`` (m, N) nearest ``guess`` (m,), upper half-plane for a complex guess."""
    g = guess.real + 1j * np.abs(guess.imag)
    lam = np.take_along_axis(w, np.abs(w - g[:, None]).argmin(axis=1)[:, None], axis=1)[:, 0]
    # A real root of a real matrix: drop the round-off imaginary part.
    return np.where(guess.imag == 0, lam.real + 0j, lam)


def _root_near(A: np.ndarray, lam_pred: np.ndarray, x0: np.ndarray, sep: np.ndarray):
    """Per matrix ``A[e]``, its eigenvalue nearest ``lam_pred[e]`` and (where continued) its eigenvector.

    Shifted inverse and Rayleigh-quotient iterations from ``x0`` (the
    crossing's eigenvector); a root found within a quarter of ``sep`` (the
    unperturbed root's distance to its nearest neighbour) of the prediction
    is the nearest one, otherwise the full eigenvalue solution decides.
    """
    lam, x, ok = _root_at(A, lam_pred, x0, True, each=True)
    ok &= np.abs(lam - lam_pred) <= 0.25 * sep
    bad = np.flatnonzero(~ok)
    if bad.size:
        W = np.linalg.eigvals(A[bad])
        lam[bad] = np.take_along_axis(W, np.abs(W - lam_pred[bad][:, None]).argmin(axis=1)[:, None], axis=1)[:, 0]
        x[bad] = x0[bad]
    return lam, x


def _table_point(pert: ClosedLoopPerturbation, mismatch, max_steps: int):
    """Crossings of the closed loop on the table's structural rows, by Newton steps from ``pert`` (m,).

    At ``(q, omega)`` the table differs from the fit by ``dQ = Q - Q~`` at
    ``k = omega b / V(q)`` (structural rows; structural and control
    columns), which on the axis is a constant added to ``A0`` of Eq. 13.
    The root of the closed-loop matrix with that ``A0`` nearest the
    prediction (at the first step the first-order shift ``y^H dA x / y^H
    x``) moves ``q`` by ``-Re(lambda) / Re(lambda_q)`` and sets ``omega =
    Im(lambda) + Im(lambda_q) dq``; the next step re-evaluates ``dQ`` there.
    Returns ``(q, omega)``, NaN where the steps do not settle.
    """
    asm = pert.assembly
    q0, w0 = pert.q.copy(), pert.omega.copy()
    q, w = q0.copy(), w0.copy()
    static = w0 == 0.0
    lam_pred = pert.lam.copy()
    x = pert.x.copy()
    sep = pert.sep if pert.sep is not None else np.zeros(q.size)
    act = np.ones(q.size, bool)
    b = asm.system.b
    for step in range(max_steps):
        i = np.flatnonzero(act)
        if i.size == 0:
            break
        k = w[i] * b / asm.V(q[i])
        A = asm.with_mismatch(q[i], mismatch(k))
        if step == 0:
            # The prediction of the perturbed root: first order in the mismatch.
            sub = ClosedLoopPerturbation(q[i], w[i], pert.lam[i], pert.x[i], pert.y[i], pert.lam_q[i], asm)
            lam_pred[i] = pert.lam[i] + sub.eigenvalue_shift(A - asm.matrix(q[i]))
        lam, x[i] = _root_near(A, lam_pred[i], x[i], sep[i])
        lam = np.where(static[i], lam.real + 0j, lam)
        lq = pert.lam_q[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            dq = -lam.real / lq.real
            w_new = np.where(static[i], 0.0, lam.imag + lq.imag * dq)
        bad = ~(np.isfinite(dq) & np.isfinite(w_new)) | (q[i] + dq <= 0) | (np.abs(q[i] + dq - q0[i]) > 0.5 * q0[i]) \
            | (w_new < 0)
        q[i[bad]] = w[i[bad]] = np.nan
        act[i[bad]] = False
        g = i[~bad]
        dw = w_new[~bad] - w[g]
        q[g] += dq[~bad]
        w[g] = w_new[~bad]
        lam_pred[g] = 1j * w[g]
        # Two digits of the total move, as the open-loop estimate.
        tq = np.maximum(1e-5 * q[g], 0.1 * np.abs(q[g] - q0[g]))
        tw = np.maximum(1e-5 * w[g], 0.1 * np.abs(w[g] - w0[g]))
        done = (np.abs(dq[~bad]) <= tq) & (np.abs(dw) <= tw)
        act[g[done]] = False
    return q, w


def closed_loop_flutter_error(pert: ClosedLoopPerturbation, *, dGK_structural: np.ndarray,
                              aero_fit: Aero | None = None, aero_table: Aero | None = None,
                              max_steps: int = 4, structural_response=None) -> dict:
    """Estimated relative errors of ``q`` and ``omega`` of closed-loop crossings: structural and aerodynamic parts.

    The closed-loop counterpart of :func:`app.numerics.sensitivity.flutter_error`.

    Parameters
    ----------
    pert : ClosedLoopPerturbation
        :func:`closed_loop_perturbation` of the crossings.
    dGK_structural : ndarray, shape (n, n)
        :func:`~app.numerics.sensitivity.structural_error_matrix` of the case.
    aero_fit, aero_table : callable, optional
        ``k -> (Q, dQ/dk)`` of the Eq. 13 fit the loop was assembled from
        and of the tabulated data, structural rows and the first ``c``
        columns, ``n <= c <= n + n_c`` (the structural block, or with the
        control columns: :func:`~app.numerics.sensitivity.rfa_on_axis`,
        :func:`~app.numerics.sensitivity.table_on_axis` with ``cols``);
        without them the aerodynamic part is 0.
    max_steps : int
        Newton steps of the aerodynamic part.
    structural_response : (ndarray, ndarray), optional
        ``pert.response(dGK=dGK_structural[None])`` with its direction axis
        dropped, each (m,), where the caller formed it already (with other
        directions in the same call): then ``dGK_structural`` is not used.

    Returns
    -------
    dict of ndarray, shape (m,)
        ``structural``, ``aerodynamic``: signed estimates of ``(q - q_true) /
        q_true`` from each source; ``q``: their absolute sum (NaN when a part
        cannot be formed); ``omega``: the same for ``omega`` (NaN for divergence).
    """
    q, omega = pert.q, pert.omega
    if structural_response is None:
        dq_s, dw_s = pert.response(dGK=np.asarray(dGK_structural, dtype=float)[None])
        dq_s, dw_s = dq_s[:, 0], dw_s[:, 0]
    else:
        dq_s, dw_s = (np.asarray(x, dtype=float) for x in structural_response)
    dq_a = dw_a = np.zeros(q.shape)
    if aero_fit is not None and aero_table is not None and q.size:
        def mismatch(k):  # noqa: ANN001, ANN202
            return aero_table(k)[0] - aero_fit(k)[0]

        q_t, w_t = _table_point(pert, mismatch, max_steps)
        dq_a, dw_a = q_t - q, w_t - omega
    return relative_errors(q, omega, (dq_s, dw_s), (dq_a, dw_a))
