"""Plant in series with the actuators, and the loop closed through the law (Eqs. 7, 11, 13, 14).

Open loop ``delta_c, w_g -> y`` and closed loop ``r, w_g -> y`` state-space systems, stacked over cases.

Plant (Eqs. 11, 13, 14)
-----------------------
The columns of the Eq. 13 approximation of an :class:`AeroelasticSystem`
are ``[structural (n) | control (n_c) | gust (n_g)]``; ``n_c`` is the
number of actuators given, the remaining extra columns are gust columns.
With the discrete displacements ``x = phi_b xi + phi_c delta`` the kinetic
energy contributes ``phi_b^T M phi_c delta'' = M_cb delta''`` (Eqs. 7, 11)
to the structural equations; moving every input term to the right-hand
side (internal Eq. 14 sign, aerodynamics on the left) gives::

    GM xi'' + GB xi' + GK xi + q Q~_bb(s_bar) xi
        = -q Q~_bc(s_bar) delta - M_cb delta'' - q Q~_bg(s_bar) w_g

so with the lag states of Eq. 14 (``x_p = [xi, xi', x_a]``)::

    x_p' = A_p x_p + B_c [delta; delta'; delta''] + B_g [w_g; w_g'; w_g'']

``A_p`` as :func:`~app.numerics.statespace.aeroelastic_state_matrix`,
``B_c, B_g`` as :func:`~app.numerics.statespace.input_matrices` (which
uses exactly this sign).  Gust inputs ``w_g`` are in the units of the GAF
gust columns (e.g. gust velocity over ``V``); their first and second time
derivatives are explicit inputs (see :func:`~.timeresp.discrete_gust`),
``A2_g = 0`` in Eq. 13 makes the third of them inactive.

The loop is closed with the positive-sign law ``delta_c = K(s) y + r``.
State order of the assembled systems: ``[xi, xi', x_a, x_act, x_c]``.

Examples
--------
One undamped mode (``GK = 4``) with one control column, a first-order
actuator ``2 / (s + 2)`` and a displacement sensor:

>>> from app.numerics.control import Sensor, actuator, sensor_matrix, static_law
>>> z = np.zeros((1, 2))
>>> sys_ = AeroelasticSystem(np.eye(1), [[0.0]], [[4.0]], [[0.0, 1.0]], z, z,
...                          np.zeros((1, 0)), np.zeros((0, 2)), np.zeros(0), b=1.0)
>>> C_s, act, law = sensor_matrix(np.eye(1), [Sensor((0,))]), actuator([2.0], [1.0, 2.0]), static_law([[0.0]])
>>> A, B, C, D = open_loop_system(sys_, 1.0, 1.0, [act], C_s)
>>> A.shape, B.shape, C.shape   # xi, xi', actuator state
((3, 3), (3, 1), (1, 3))
>>> closed_loop_system(sys_, 1.0, 1.0, [act], C_s, law)[0].shape
(3, 3)
>>> A = closed_loop_state_matrix(sys_, [0.0, 1.0], 1.0, [act], C_s, law)
>>> lam = np.linalg.eigvals(A[0])           # zero gain: structure and actuator pole
>>> np.round(np.sort(lam.real), 12) + 0.0, np.round(np.sort(lam.imag), 12) + 0.0
(array([-2.,  0.,  0.]), array([-2.,  0.,  2.]))
"""

from __future__ import annotations

import numpy as np

from ..stability.path import _flight_coeffs
from ..statespace import AeroelasticSystem, _affine_dq, _affine_matrix, _real_array
from .blocks import ControlLaw, _check_law, _check_sensors, _law_arrays, _stack_actuators


def _setup(system, actuators, sensors, M_cb):
    if not isinstance(system, AeroelasticSystem):
        raise ValueError("system: must be an AeroelasticSystem")
    n = system.n
    acts, A_a, B_a, C_a, D_a = _stack_actuators(actuators)
    n_c = len(acts)
    n_x = system.A0.shape[1] - n
    if n_x < n_c:
        raise ValueError(
            f"actuators: {n_c} actuators but the Eq. 13 model has only {n_x} columns beyond the {n} modes"
        )
    n_g = n_x - n_c
    Mc = np.zeros((n, n_c)) if M_cb is None else _real_array(M_cb, "M_cb")
    if Mc.shape != (n, n_c):
        raise ValueError(f"M_cb: shape must be ({n}, {n_c}) (modes, control surfaces), got {Mc.shape}")
    C_s = _check_sensors(sensors, n)
    # Highest derivative of delta_i the plant uses decides the relative degree required.
    n_cols = n + n_x
    ctrl = slice(n, n + n_c)
    uses = np.zeros((3, n_c), bool)
    uses[0] = np.any(system.A0[:, ctrl] != 0, axis=0)
    uses[1] = np.any(system.A1[:, ctrl] != 0, axis=0) | np.any(system.E[:, ctrl] != 0, axis=0)
    uses[2] = np.any(system.A2[:, ctrl] != 0, axis=0) | np.any(Mc != 0, axis=0)
    need = np.where(uses[2], 2, np.where(uses[1], 1, 0))
    for i, a in enumerate(acts):
        if a.relative_degree < need[i]:
            why = "M_cb or A2" if need[i] == 2 else "A1 or E"
            raise ValueError(
                f"actuators[{i}]: relative degree {a.relative_degree} < {need[i]}: the plant uses "
                f"delta{''.join(chr(39) * int(need[i]))} of surface {i} ({why} column non-zero), which needs "
                "a command derivative; use an actuator with deg D - deg N >= " + str(int(need[i]))
            )
    # Derivatives the plant does not use are zeroed so no unrealizable row leaks.
    keep = np.zeros(3 * n_c, bool)
    for j in range(3):
        keep[j * n_c:(j + 1) * n_c] = uses[j]
    C_a = np.where(keep[:, None], C_a, 0.0)
    D_a = np.where(keep[:, None], D_a, 0.0)
    Mx = np.zeros((n, n_x))
    Mx[:, :n_c] = Mc
    return dict(n=n, n_c=n_c, n_g=n_g, n_cols=n_cols, Mx=Mx, C_s=C_s,
                act=(A_a, B_a, C_a, D_a), acts=acts)


def _setup_loop(system, actuators, sensors, law, M_cb):
    """:func:`_setup` and the law checked against its actuators and sensor outputs."""
    ctx = _setup(system, actuators, sensors, M_cb)
    return ctx, _check_law(law, ctx["n_c"], ctx["C_s"].shape[0])


def _command_groups(acts, law) -> np.ndarray:
    """Per actuator, the actuator whose state stands for it in the reduced loop (-1: never commanded).

    ``law`` is ``(A_c, B_c, C_c, D_c)``, with any leading stack axes (one
    answer per law, shape ``(..., n_c)``).  Actuator ``i`` follows the first
    ``j < i`` that stands for itself, has the same dynamics (``A``, ``B``)
    and gets the same command row ``[D_c, C_c]`` (bitwise): the difference
    of their states is then uncontrollable, ``d' = A d``.  An actuator whose
    row is zero is never commanded (``delta_c,i = 0``, even through a
    feed-through loop), so its whole state evolves on its own.
    """
    _Ac, _Bc, Cc, Dc = law
    rows = np.concatenate([np.asarray(Dc, dtype=float), np.asarray(Cc, dtype=float)], axis=-1)
    out = np.where(rows.any(axis=-1), np.arange(len(acts)), -1)
    for i, a in enumerate(acts):
        for j in range(i - 1, -1, -1):  # the first such j wins
            if np.array_equal(acts[j].A, a.A) and np.array_equal(acts[j].B, a.B):
                same = (out[..., j] == j) & (out[..., i] >= 0) & np.all(rows[..., j, :] == rows[..., i, :], axis=-1)
                out[..., i] = np.where(same, j, out[..., i])
    return out


def _reduce_actuators(ctx, groups):
    """The loop without the actuator states the law cannot excite: ``(reduced ctx, stationary roots)``.

    ``groups`` as :func:`_command_groups` (one law); the reduced ``acts``
    are the actuators that stand for themselves.  In the coordinates ``[x_p,
    x_rep, d, x_c]`` (``d`` the states of the never-commanded actuators and
    the differences ``x_i - x_rep`` of the followers) the closed-loop matrix
    is block upper triangular with ``d' = A d`` at every ``q``, so its
    eigenvalues are those of the matrix with ``d = 0`` (each follower's
    outputs read from its representative's state, the others' from none) and
    the poles of the ``d`` actuators, which never move.  Exact: the reduced
    matrix is assembled from the same arrays, nothing is rounded.
    """
    acts = ctx["acts"]
    A_a, B_a, C_a, D_a = ctx["act"]
    n_c = ctx["n_c"]
    off = np.concatenate([[0], np.cumsum([a.order for a in acts])]).astype(int)
    reps = [i for i, g in enumerate(groups) if g == i]
    pos = dict(zip(reps, np.concatenate([[0], np.cumsum([acts[k].order for k in reps])]).astype(int)))
    P = sum(acts[k].order for k in reps)
    A = np.zeros((P, P))
    B = np.zeros((P, n_c))
    C = np.zeros((C_a.shape[0], P))
    for k in reps:
        r, s = slice(pos[k], pos[k] + acts[k].order), slice(off[k], off[k + 1])
        A[r, r] = A_a[s, s]
        B[r, k] = B_a[s, k]
    fixed = []
    for i, g in enumerate(groups):
        s = slice(off[i], off[i + 1])
        if g >= 0:
            C[:, pos[g]:pos[g] + acts[i].order] += C_a[:, s]
        if g != i:
            fixed.append(np.linalg.eigvals(A_a[s, s]))
    stationary = np.concatenate(fixed).astype(complex) if fixed else np.zeros(0, complex)
    return dict(ctx, act=(A, B, C, D_a), acts=[acts[k] for k in reps]), stationary


def _flight(q, V):
    """Validated flight conditions: ``q`` and ``V`` as 1-D arrays of one length, and whether ``q`` was a scalar."""
    q = _real_array(q, "q")
    V = _real_array(V, "V")
    if q.ndim > 1:
        raise ValueError(f"q: must be a scalar or 1-D, got shape {q.shape}")
    if np.any(q < 0.0):
        raise ValueError("q: dynamic pressure must be non-negative")
    q1 = np.atleast_1d(q)
    V1 = np.atleast_1d(V)
    if V1.ndim != 1 or V1.size not in (1, q1.size):
        raise ValueError(f"V: must be a scalar or match q's length {q1.size}, got shape {V.shape}")
    if np.any(V1 <= 0.0):
        raise ValueError("V: airspeed must be positive")
    return q1, np.broadcast_to(V1, q1.shape), q.ndim == 0


def _aero_parts(system):
    """The Eq. 13 arrays ``(A0, A1, A2, D, E, R)`` of a validated system."""
    return system.A0, system.A1, system.A2, system.D, system.E, system.R


def _plant_stack(aero, GM, GB, GK, Mx, q, c1, c2, vb):
    """Eq. 14 plant ``A_p`` and its input matrix ``B_u`` for a stack of cases.

    ``aero = (A0, A1, A2, D, E, R)`` is the shared Eq. 13 model; ``GM, GB,
    GK`` (``bs + (n, n)``), the inertial coupling ``Mx`` (``bs + (n,
    n_x)``, Eq. 11, zero for gust columns) and the flight coefficients
    ``q, c1 = q b / V, c2 = q b^2 / V^2, vb = V / b`` (shape ``bs``)
    broadcast against each other, and so may ``A0, A1, A2`` (a perturbed
    approximation per case).  Complex coefficients (a complex-step
    derivative) pass through.  Returns ``A_p`` (``bs + (N_p, N_p)``, as
    :func:`~app.numerics.statespace.aeroelastic_state_matrix`) and ``B_u``
    (``bs + (N_p, 3 n_x)``, columns ``[u, u', u'']`` as
    :func:`~app.numerics.statespace.input_matrices`).
    """
    A0, A1, A2, D, E, R = aero
    n = GM.shape[-1]
    m, n_x = R.size, A0.shape[-1] - n
    Np = 2 * n + m
    qe, c1e, c2e, vbe = (np.asarray(x)[..., None, None] for x in (q, c1, c2, vb))
    Mbar = GM + c2e * A2[..., :n]  # Eq. 14, M_bar
    blocks = [GK + qe * A0[..., :n], GB + c1e * A1[..., :n], qe * D,
              qe * A0[..., n:], c1e * A1[..., n:], c2e * A2[..., n:] + Mx]
    bs = np.broadcast_shapes(Mbar.shape[:-2], *(x.shape[:-2] for x in blocks))
    rhs = np.concatenate([np.broadcast_to(x, bs + x.shape[-2:]) for x in blocks], axis=-1)
    c2a = np.asarray(c2)
    try:
        if c2a.size > 1 and np.all(c2a == c2a.flat[0]):
            # Matched flight: c2 = rho b^2 / 2 for every q, one M_bar per case.
            S = np.linalg.inv(GM + c2a.flat[0] * A2[..., :n]) @ rhs
        else:
            S = np.linalg.solve(np.broadcast_to(Mbar, bs + (n, n)), rhs)
    except np.linalg.LinAlgError as exc:
        raise ValueError("GM: M_bar = GM + q b^2/V^2 A2 is singular") from exc
    A_p = np.zeros(bs + (Np, Np), S.dtype)
    A_p[..., :n, n:2 * n] = np.eye(n)
    A_p[..., n:2 * n, :] = -S[..., :Np]
    A_p[..., 2 * n:, n:2 * n] = E[:, :n]
    A_p[..., 2 * n:, 2 * n:] = vbe * np.diag(R)
    B_u = np.zeros(bs + (Np, 3 * n_x), S.dtype)
    B_u[..., n:2 * n, :] = -S[..., Np:]
    B_u[..., 2 * n:, n_x:2 * n_x] = E[:, n:]
    return A_p, B_u


def _open_loop_stack(ctx, A_p, B_u):
    """Plant in series with the actuators, stacked: inputs ``[delta_c; w_g3]``, outputs ``y``."""
    n, n_c, n_g = ctx["n"], ctx["n_c"], ctx["n_g"]
    n_x = n_c + n_g
    cols_c = np.concatenate([j * n_x + np.arange(n_c) for j in range(3)])
    cols_g = np.concatenate([j * n_x + n_c + np.arange(n_g) for j in range(3)])
    Bc3, Bg3 = B_u[..., cols_c], B_u[..., cols_g]
    A_a, B_a, C_a, D_a = ctx["act"]
    bs = A_p.shape[:-2]
    Np, Na = A_p.shape[-1], A_a.shape[0]
    A = np.zeros(bs + (Np + Na, Np + Na), A_p.dtype)
    A[..., :Np, :Np] = A_p
    A[..., :Np, Np:] = Bc3 @ C_a
    A[..., Np:, Np:] = A_a
    B = np.zeros(bs + (Np + Na, n_c + 3 * n_g), A_p.dtype)
    B[..., :Np, :n_c] = Bc3 @ D_a
    B[..., :Np, n_c:] = Bg3
    B[..., Np:, :n_c] = B_a
    C_s = ctx["C_s"]
    # [xi; xi'] are states, xi'' the second block row of the state equation (exact feed-through).
    C = C_s[:, :2 * n] @ np.eye(2 * n, Np + Na) + C_s[:, 2 * n:] @ A[..., n:2 * n, :]
    D = C_s[:, 2 * n:] @ B[..., n:2 * n, :]
    return A, B, C, D


def _open_loop(system, ctx, q, V, who: str):
    """Plant in series with the actuators at the one flight condition ``(q, V)`` that ``who`` takes.

    Inputs ``[delta_c; w_g3]``, outputs ``y``.
    """
    q1, V1, scalar = _flight(q, V)
    if not scalar:
        raise ValueError(f"q: {who} takes one flight condition (a scalar q)")
    s = system
    q = np.float64(float(q1[0]))
    A_p, B_u = _plant_stack(_aero_parts(s), s.GM, s.GB, s.GK, ctx["Mx"], q,
                            *_flight_coeffs(None, s.b, q, np.float64(float(V1[0]))))
    return _open_loop_stack(ctx, A_p, B_u)


def _close(A, B, C, D, n_c: int, law, state_only: bool = False):
    """Positive feedback ``delta_c = K(s) y + r`` around ``(A, B, C, D)`` (first ``n_c`` inputs).

    ``law`` is a :class:`ControlLaw` or its ``(A_c, B_c, C_c, D_c)``; every
    array may carry leading stack axes, broadcast against each other.  With
    ``state_only`` only the closed-loop state matrix is formed (B, C, D are None).
    """
    Ac, Bc, Cc, Dc = _law_arrays(law) if isinstance(law, ControlLaw) else law
    B1, B2 = B[..., :n_c], B[..., n_c:]
    D1, D2 = D[..., :n_c], D[..., n_c:]
    Delta = np.eye(n_c) - Dc @ D1
    try:
        Di = np.linalg.inv(Delta)
    except np.linalg.LinAlgError as exc:
        raise ValueError("law: I - D_c D_yu is singular, the algebraic loop through the feed-through is ill-posed") from exc
    KuX, Kuc, Kuw, Kur = Di @ Dc @ C, Di @ Cc, Di @ Dc @ D2, Di
    Nx, Nc = A.shape[-1], Ac.shape[-1]
    bs = np.broadcast_shapes(A.shape[:-2], KuX.shape[:-2], Ac.shape[:-2], Bc.shape[:-2])
    dt = np.result_type(A, KuX, Ac)
    Acl = np.zeros(bs + (Nx + Nc, Nx + Nc), dt)
    Acl[..., :Nx, :Nx] = A + B1 @ KuX
    Acl[..., :Nx, Nx:] = B1 @ Kuc
    Acl[..., Nx:, :Nx] = Bc @ (C + D1 @ KuX)
    Acl[..., Nx:, Nx:] = Ac + Bc @ D1 @ Kuc
    if state_only:
        return Acl, None, None, None
    Bcl = np.zeros(bs + (Nx + Nc, B.shape[-1]), dt)
    Bcl[..., :Nx, :n_c] = B1 @ Kur
    Bcl[..., :Nx, n_c:] = B2 + B1 @ Kuw
    Bcl[..., Nx:, :n_c] = Bc @ D1 @ Kur
    Bcl[..., Nx:, n_c:] = Bc @ (D2 + D1 @ Kuw)
    Ccl = np.concatenate([np.broadcast_to(C + D1 @ KuX, bs + C.shape[-2:]),
                          np.broadcast_to(D1 @ Kuc, bs + (C.shape[-2], Nc))], axis=-1)
    Dcl = np.concatenate([np.broadcast_to(D1 @ Kur, bs + (D.shape[-2], n_c)),
                          np.broadcast_to(D2 + D1 @ Kuw, bs + D2.shape[-2:])], axis=-1)
    return Acl, Bcl, Ccl, Dcl


def _closed_matrix(aero, ctx, law, GM, GB, GK, Mx, q, c1, c2, vb):
    """Closed-loop system matrix of a stack of cases (shapes as :func:`_plant_stack`)."""
    A_p, B_u = _plant_stack(aero, GM, GB, GK, Mx, q, c1, c2, vb)
    return _close(*_open_loop_stack(ctx, A_p, B_u), ctx["n_c"], law, state_only=True)[0]


def _affine_terms(aero, ctx, law, GM, GB, GK, Mx, c2):
    """``K`` (``bs + (4, N, N)``) with ``A_cl = K_0 + q K_q + c1 K_c1 + vb K_vb`` at the fixed ``c2``, or None.

    With ``M_bar = GM + c2 A2`` fixed (matched flight: ``c2 = rho b^2 / 2``)
    and no actuator feed-through (``D_a = 0``: no algebraic loop, a constant
    command input), every block of :func:`_closed_matrix` is affine in ``q,
    c1, vb``, so one complex evaluation per coefficient, ``A(i e_k) = K_0 + i
    K_k``, gives each term to round-off (no difference is taken).  Shapes of
    ``GM, GB, GK, Mx`` and of the law's arrays as :func:`_closed_matrix`.
    """
    if np.any(ctx["act"][3]):
        return None
    unit = 1j * np.eye(3)
    ex = lambda x: np.asarray(x)[..., None, :, :]  # noqa: E731
    Z = _closed_matrix(aero, ctx, tuple(ex(x) for x in law), ex(GM), ex(GB), ex(GK), ex(Mx),
                       unit[0], unit[1], np.full(3, float(c2)), unit[2])
    return np.concatenate([Z[..., :1, :, :].real, Z.imag], axis=-3)


def _a0_shift(ctx, law, M_inv, dQ, N: int):
    """``d A_cl / d q`` of adding ``dQ`` to ``A0`` of Eq. 13, with no actuator feed-through: ``bs + (N, N)``.

    ``dQ`` (``bs + (n, c)``, ``n <= c <= n + n_c``) holds the structural
    columns and the first ``c - n`` control columns; ``M_inv`` is
    ``M_bar^-1`` of the case (Eq. 14); ``N`` the closed loop's order.
    ``A0`` enters as ``q A0`` on the right of ``M_bar xi'' = ...`` only, so
    the change sits in the ``xi''`` rows of the open loop, ``dR = -M_bar^-1
    [dQ_s, 0, 0, dQ_c C_a]`` per unit ``q`` (the control columns through the
    actuators' ``delta`` outputs), and reaches the feedback rows only through
    acceleration sensors (``C_s''`` on ``xi''``): ``B_a D_c C_s'' dR`` on the
    actuator rows, ``B_c C_s'' dR`` on the controller's.  With ``D_a = 0``
    the loop has no algebraic part, so ``A_cl(q, A0 + dQ) = A_cl(q, A0) + q``
    times this, exactly.
    """
    n = ctx["n"]
    _A_a, B_a, C_a, _D_a = ctx["act"]
    Ac, Bc, _Cc, Dc = law
    Na, Nc = B_a.shape[0], np.shape(Ac)[-1]
    Nx = N - Nc
    Np = Nx - Na
    dQ = np.asarray(dQ)
    k = dQ.shape[-1] - n
    dR = np.zeros(dQ.shape[:-2] + (n, Nx), np.result_type(dQ, M_inv))
    dR[..., :n] = -(M_inv @ dQ[..., :n])
    if k > 0:
        dR[..., Np:] = -(M_inv @ (dQ[..., n:] @ C_a[:k]))
    out = np.zeros(dQ.shape[:-2] + (N, N), dR.dtype)
    out[..., n:2 * n, :Nx] = dR
    C2 = ctx["C_s"][:, 2 * n:]
    if np.any(C2):
        y = C2 @ dR
        out[..., Np:Nx, :Nx] += B_a @ (Dc @ y)
        out[..., Nx:, :Nx] = Bc @ y
    return out


def open_loop_system(system, q, V, actuators, sensors, *, M_cb=None):
    """Open-loop aeroservoelastic system from actuator commands (and gusts) to sensors.

    Parameters
    ----------
    system : AeroelasticSystem
        Eq. 13/14 plant; ``A0`` columns ``[n modes | n_c controls | n_g gusts]``.
    q, V : float
        Dynamic pressure and airspeed of one flight condition.
    actuators : sequence of Actuator
        One per control column (``n_c`` of them).
    sensors : array_like, shape (n_y, 3 n)
        ``C_s`` from :func:`sensor_matrix`.
    M_cb : array_like, shape (n, n_c), optional
        Control mass-coupling matrix of the basic modes (Eqs. 7, 11).

    Returns
    -------
    A, B, C, D : ndarray
        States ``[xi, xi', x_a, x_act]``; inputs ``[delta_c (n_c);
        w_g, w_g', w_g'' (3 n_g)]``; outputs ``y (n_y)``.

    Raises
    ------
    ValueError
        Inconsistent sizes, an actuator of too low relative degree, or an
        invalid flight condition, naming the argument.
    """
    return _open_loop(system, _setup(system, actuators, sensors, M_cb), q, V, "open_loop_system")


def closed_loop_system(system, q, V, actuators, sensors, law, *, M_cb=None):
    """Closed-loop aeroservoelastic system ``delta_c = K(s) y + r``.

    Parameters
    ----------
    system, q, V, actuators, sensors, M_cb :
        As in :func:`open_loop_system`.
    law : ControlLaw
        :func:`static_law` or :func:`compensator` with ``n_c`` outputs and
        ``n_y`` inputs.

    Returns
    -------
    A, B, C, D : ndarray
        States ``[xi, xi', x_a, x_act, x_c]``; inputs ``[r (n_c); w_g,
        w_g', w_g'' (3 n_g)]``; outputs ``y``.

    Raises
    ------
    ValueError
        As :func:`open_loop_system`; a law of the wrong shape (``law``,
        naming ``K_g``/``D_c``); an ill-posed algebraic loop.
    """
    ctx, law = _setup_loop(system, actuators, sensors, law, M_cb)
    return _close(*_open_loop(system, ctx, q, V, "closed_loop_system"), ctx["n_c"], law)


def closed_loop_state_matrix(system, q, V, actuators, sensors, law, *, M_cb=None) -> np.ndarray:
    """Closed-loop system matrix: Eq. 14 augmented by actuator and control states.

    Parameters
    ----------
    system, actuators, sensors, law, M_cb :
        As in :func:`closed_loop_system`.
    q : float or array_like, shape (n_q,)
        Dynamic pressure(s).
    V : float or array_like, shape (n_q,)
        Airspeed, scalar or paired element-wise with ``q`` (matched).

    Returns
    -------
    ndarray, shape (N, N) or (n_q, N, N)
        ``N = 2 n + m + n_act + n_x``; states ``[xi, xi', x_a, x_act, x_c]``.

    Raises
    ------
    ValueError
        As :func:`closed_loop_system`.
    """
    ctx, law = _setup_loop(system, actuators, sensors, law, M_cb)
    q1, V1, scalar = _flight(q, V)
    out = _closed_matrix(_aero_parts(system), ctx, _law_arrays(law), system.GM, system.GB, system.GK, ctx["Mx"],
                         q1, *_flight_coeffs(None, system.b, q1, V1))
    return out[0] if scalar else out
