"""Closed-loop aeroservoelastic model: actuators, sensors, control laws (Eqs. 7, 10-14).

"For closed-loop aeroservoelastic analysis, the state vector of Eq. (14) is
augmented by control states and the loop is closed by relating the control
inputs to sensor outputs.  The sensor output equations are based on modal
deflection rows selected from [phi_b] of Eq. (10)" (Karpel & Wieseman 1994).
This module builds that augmented model and analyses it: frequency
responses, loop margins, time responses and the closed-loop flutter search
(all crossings of the imaginary axis along a dynamic-pressure sweep).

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

``A_p`` from :func:`~app.numerics.statespace.aeroelastic_state_matrix`,
``B_c, B_g`` from :func:`~app.numerics.statespace.input_matrices` (which
uses exactly this sign).  Gust inputs ``w_g`` are in the units of the GAF
gust columns (e.g. gust velocity over ``V``); their first and second time
derivatives are explicit inputs (see :func:`discrete_gust`), ``A2_g = 0`` in
Eq. 13 makes the third of them inactive.

Actuators
---------
One per control surface, ``delta / delta_c = N(s) / D(s)`` (the paper's
third-order actuators: ``a0 / (s^3 + a2 s^2 + a1 s + a0)``, see
:func:`third_order_actuator`).  The plant needs ``delta``, ``delta'`` and
``delta''``; for a transfer function of relative degree ``r`` the ``j``-th
derivative is ``C A^j x_act + h_j delta_c`` (``h_j`` the ``j``-th Markov
parameter) for ``j <= r`` and needs derivatives of the command for
``j > r``.  So every actuator must be stable (all poles ``Re < 0``) and
proper (``deg N <= deg D``), and at assembly its relative degree must reach
the highest derivative the plant actually uses for that surface: 2 when
``M_cb`` or ``A2_c`` is non-zero (the general case), 1 when only
``A1_c``/``E_c`` are, 0 for a purely static ``A0_c``.

Sensors
-------
``y = C_s [xi; xi'; xi'']`` with rows built by :func:`sensor_matrix` from
rows of ``phi_b`` (Eq. 10): displacement, velocity or acceleration at a DOF,
or a linear combination of DOFs (e.g. roll rate from the difference of two
vertical velocities over their distance).  Accelerations use the second
block row of the state equation, including the feed-through of ``delta,
delta', delta''`` (hence of ``delta_c`` through ``h_2``) and of the gust.

Control law
-----------
``delta_c = K(s) y + r``: a static gain matrix ``K_g`` (the paper's
zero-order law, :func:`static_law`) or a state-space compensator
``(A_c, B_c, C_c, D_c)`` (:func:`compensator`).  The law is written with
positive sign; ``r`` is the external command at the actuator inputs.  The
loop transfer for margins is taken with the classical negative-feedback
sign, ``L = -K G`` (see :func:`loop_transfer`), so the closed loop is
``det(I + L) = 0``.

State order of the assembled systems: ``[xi, xi', x_a, x_act, x_c]``.

Closed-loop flutter
-------------------
:func:`closed_loop_flutter` and :func:`closed_loop_flutter_sweep` run the
trackers of :mod:`app.numerics.flutter` on the closed-loop matrix (stacked
over flight conditions and structural variations by :func:`_closed_matrix`,
its ``q``-derivative for the Newton location by complex step).  They return
the same public records (:class:`~app.numerics.flutter.FlutterResult`,
:class:`~app.numerics.flutter.Crossing`,
:class:`~app.numerics.flutter.RootLocus`,
:class:`~app.numerics.flutter.FlutterSweepResult`), with branches named
``structural``, ``lag``, ``actuator`` or ``controller`` by their ``q = 0``
roots.  Identical actuators fed one command keep the poles of their
uncontrollable difference modes at every ``q``; the tracker treats such
stationary roots as nobody's competitor.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import scipy.linalg
import scipy.signal
from scipy.optimize import linear_sum_assignment

from .flutter import (
    _N_POINTS,
    _N_POINTS_SWEEP,
    BranchInfo,
    FlutterResult,
    FlutterSweepResult,
    _Batch,
    _check_counts,
    _crossings_on_locus,
    _dcoeffs,
    _flight_coeffs,
    _identify,
    _identify_batch,
    _k_range,
    _locus,
    _q_bounds,
    _Sweep,
    _sweep_from_args,
    _sweep_inputs,
    _sweep_parallel,
)
from .statespace import AeroelasticSystem, _aero

__all__ = [
    "Actuator",
    "ControlLaw",
    "LoopMargins",
    "Sensor",
    "actuator",
    "closed_loop_flutter",
    "closed_loop_flutter_sweep",
    "closed_loop_state_matrix",
    "closed_loop_system",
    "compensator",
    "discrete_gust",
    "frequency_response",
    "loop_margins",
    "loop_transfer",
    "open_loop_system",
    "sensor_matrix",
    "static_law",
    "third_order_actuator",
    "time_response",
]

_KINDS = ("displacement", "velocity", "acceleration")


# ---------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------
def _real(x, name: str, ndim: int | None = None) -> np.ndarray:
    arr = np.asarray(x)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{name}: must be a real numeric array, got dtype {arr.dtype}")
    arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values")
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name}: must be {ndim}-D, got shape {arr.shape}")
    return arr


def _poly(x, name: str) -> np.ndarray:
    """Polynomial coefficients (highest power first) with leading zeros removed."""
    p = np.atleast_1d(_real(x, name))
    if p.ndim != 1 or p.size == 0:
        raise ValueError(f"{name}: must be a 1-D sequence of coefficients, highest power first")
    nz = np.flatnonzero(p)
    if nz.size == 0:
        raise ValueError(f"{name}: polynomial is identically zero")
    return p[nz[0]:].copy()


# ---------------------------------------------------------------------------
# actuators
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Actuator:
    """State-space realization of one actuator ``delta / delta_c = N(s) / D(s)``.

    Attributes
    ----------
    num, den : ndarray
        Transfer-function coefficients, highest power first, ``den`` monic.
    A : ndarray, shape (p, p)
        Actuator state matrix (balanced companion form), ``p = deg D``.
    B : ndarray, shape (p, 1)
    C : ndarray, shape (3, p)
        Rows giving ``delta, delta', delta''`` from the actuator states:
        ``C[j] = c A^j``.
    h : ndarray, shape (3,)
        Feed-through of ``delta_c`` into ``delta^(j)``: the Markov parameter
        ``h_j``, exact for ``j <= relative_degree`` (zero below it).
    relative_degree : int
        ``deg D - deg N``; derivatives up to this order are available.
    poles : ndarray, complex
        Roots of ``D`` (all ``Re < 0``).
    """

    num: np.ndarray
    den: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    h: np.ndarray
    relative_degree: int
    poles: np.ndarray

    @property
    def order(self) -> int:
        """Number of actuator states ``deg D``."""
        return int(self.A.shape[0])

    def transfer(self, s) -> np.ndarray:
        """``N(s) / D(s)`` at complex ``s`` (any shape)."""
        s = np.asarray(s, dtype=complex)
        return np.polyval(self.num, s) / np.polyval(self.den, s)


def actuator(num, den) -> Actuator:
    """Validated actuator ``delta / delta_c = N(s) / D(s)``.

    Parameters
    ----------
    num, den : array_like
        Coefficients of ``N`` and ``D``, highest power first (``s`` in the
        caller's time unit, rad/s).

    Returns
    -------
    Actuator

    Raises
    ------
    ValueError
        ``num`` or ``den`` not finite/real or identically zero; ``num`` of
        higher degree than ``den`` (improper); a pole with ``Re >= 0``
        (unstable or marginally stable, named ``den``).

    Examples
    --------
    >>> act = actuator([8.0], [1.0, 6.0, 12.0, 8.0])   # 8 / (s + 2)^3
    >>> act.order, act.relative_degree
    (3, 3)
    >>> complex(act.transfer(0.0))
    (1+0j)
    """
    N = _poly(num, "num")
    D = _poly(den, "den")
    p = D.size - 1
    r = p - (N.size - 1)
    if r < 0:
        raise ValueError(
            f"num: degree {N.size - 1} exceeds the degree {p} of den (improper actuator)"
        )
    N = N / D[0]
    D = D / D[0]
    poles = np.roots(D) if p > 0 else np.zeros(0, complex)
    if np.any(poles.real >= 0.0):
        bad = poles[poles.real >= 0.0]
        raise ValueError(f"den: actuator poles {np.round(bad, 12)} have Re >= 0 (unstable actuator)")
    # Companion form of N/D = d0 + N_sp/D: x_p^(p) driven by delta_c.
    Npad = np.concatenate([np.zeros(p + 1 - N.size), N])
    d0 = Npad[0]
    N_sp = Npad[1:] - d0 * D[1:]  # strictly proper numerator, highest power first
    A = np.zeros((p, p))
    if p:
        A[:-1, 1:] = np.eye(p - 1)
        A[-1, :] = -D[1:][::-1]
    B = np.zeros((p, 1))
    if p:
        B[-1, 0] = 1.0
    c = N_sp[::-1].reshape(1, p)
    if p:
        # Diagonal power-of-two scaling: conditioning without rounding the structure.
        _, (sc, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
        A = A * (1.0 / sc)[:, None] * sc[None, :]
        B = B / sc[:, None]
        c = c * sc[None, :]
    # delta^(j) = c A^j x + h_j delta_c with the Markov parameters h = [d0, cB, cAB]
    # (valid for j <= r; below r they vanish, at r it is the leading-coefficient ratio).
    Cj = np.zeros((3, p))
    row = c[0].copy()
    for j in range(3):
        Cj[j] = row
        row = row @ A if p else row
    h = np.array([d0, float(Cj[0] @ B[:, 0]) if p else 0.0, float(Cj[1] @ B[:, 0]) if p else 0.0])
    h[: min(r, 3)] = 0.0
    if r <= 2:
        h[r] = N[0]
    return Actuator(N, D, A, B, Cj, h, int(r), poles)


def third_order_actuator(a0: float, a1: float, a2: float) -> Actuator:
    """The paper's third-order actuator ``a0 / (s^3 + a2 s^2 + a1 s + a0)``.

    Unit static gain; stable iff ``a0, a1, a2 > 0`` and ``a1 a2 > a0``
    (Routh), otherwise :func:`actuator` refuses it.

    Examples
    --------
    >>> act = third_order_actuator(8.0, 12.0, 6.0)
    >>> np.allclose(np.sort(act.poles.real), -2.0, atol=1e-4)
    True
    """
    return actuator([a0], [1.0, a2, a1, a0])


def _stack_actuators(actuators):
    """Block-diagonal realization of all actuators with outputs ``[delta; delta'; delta'']``."""
    if isinstance(actuators, Actuator):
        actuators = [actuators]
    try:
        acts = list(actuators)
    except TypeError as exc:
        raise ValueError("actuators: must be a sequence of Actuator (see actuator())") from exc
    if not acts:
        raise ValueError("actuators: at least one actuator (control surface) is required")
    for i, a in enumerate(acts):
        if not isinstance(a, Actuator):
            raise ValueError(f"actuators[{i}]: must be an Actuator (see actuator()), got {type(a).__name__}")
    n_c = len(acts)
    p = sum(a.order for a in acts)
    A = np.zeros((p, p))
    B = np.zeros((p, n_c))
    C = np.zeros((3 * n_c, p))
    Dd = np.zeros((3 * n_c, n_c))
    o = 0
    for i, a in enumerate(acts):
        sl = slice(o, o + a.order)
        A[sl, sl] = a.A
        B[sl, i] = a.B[:, 0]
        for j in range(3):
            C[j * n_c + i, sl] = a.C[j]
            Dd[j * n_c + i, i] = a.h[j]
        o += a.order
    return acts, A, B, C, Dd


# ---------------------------------------------------------------------------
# sensors
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Sensor:
    """One sensor output ``y = sum_j w_j phi_b[dof_j] xi^(kind)``.

    Attributes
    ----------
    dofs : tuple of int
        Rows of the sensor modal-deflection matrix (rows of ``phi_b``, Eq. 10).
    weights : tuple of float
        Coefficients of the combination (default all 1).
    kind : {"displacement", "velocity", "acceleration"}
        Time derivative measured.
    """

    dofs: tuple
    weights: tuple | None = None
    kind: str = "displacement"


def sensor_matrix(phi_s, sensors) -> np.ndarray:
    """Output matrix ``C_s`` of ``y = C_s [xi; xi'; xi'']`` from modal rows (Eq. 10).

    Parameters
    ----------
    phi_s : array_like, shape (n_rows, n)
        Modal deflections of the candidate sensor DOFs (rows of ``phi_b``;
        slopes for rotation sensors).
    sensors : sequence of Sensor
        One output each.

    Returns
    -------
    ndarray, shape (n_y, 3 n)

    Raises
    ------
    ValueError
        ``phi_s`` not 2-D; an empty sensor list; a DOF outside the rows of
        ``phi_s``; weights of the wrong length; an unknown ``kind``.

    Examples
    --------
    >>> phi = np.array([[1.0, 0.0], [0.0, 2.0]])
    >>> sensor_matrix(phi, [Sensor((1,), kind="velocity")])
    array([[0., 0., 0., 2., 0., 0.]])
    >>> sensor_matrix(phi, [Sensor((0, 1), (0.5, -0.5))])   # difference of two DOFs
    array([[ 0.5, -1. ,  0. ,  0. ,  0. ,  0. ]])
    """
    phi_s = _real(phi_s, "phi_s", 2)
    n_rows, n = phi_s.shape
    if isinstance(sensors, Sensor):
        sensors = [sensors]
    sensors = list(sensors)
    if not sensors:
        raise ValueError("sensors: at least one sensor is required")
    C = np.zeros((len(sensors), 3 * n))
    for i, s in enumerate(sensors):
        if not isinstance(s, Sensor):
            raise ValueError(f"sensors[{i}]: must be a Sensor, got {type(s).__name__}")
        dofs = np.atleast_1d(np.asarray(s.dofs))
        if dofs.ndim != 1 or dofs.size == 0 or dofs.dtype.kind not in "iu":
            raise ValueError(f"sensors[{i}].dofs: must be a non-empty sequence of integer row indices")
        if np.any(dofs < 0) or np.any(dofs >= n_rows):
            raise ValueError(
                f"sensors[{i}].dofs: {dofs.tolist()} outside the {n_rows} rows of phi_s (0..{n_rows - 1})"
            )
        w = np.ones(dofs.size) if s.weights is None else np.atleast_1d(_real(s.weights, f"sensors[{i}].weights"))
        if w.shape != (dofs.size,):
            raise ValueError(f"sensors[{i}].weights: need {dofs.size} coefficients, got shape {w.shape}")
        if s.kind not in _KINDS:
            raise ValueError(f"sensors[{i}].kind: must be one of {_KINDS}, got {s.kind!r}")
        j = _KINDS.index(s.kind)
        C[i, j * n:(j + 1) * n] = w @ phi_s[dofs]
    return C


# ---------------------------------------------------------------------------
# control laws
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ControlLaw:
    """Control law ``x_c' = A_c x_c + B_c y``, ``delta_c = C_c x_c + D_c y``.

    A static law (the paper's zero-order law) has no states and ``D_c = K_g``.
    """

    A_c: np.ndarray
    B_c: np.ndarray
    C_c: np.ndarray
    D_c: np.ndarray

    @property
    def n_states(self) -> int:
        """Number of compensator states."""
        return int(self.A_c.shape[0])

    @property
    def n_inputs(self) -> int:
        """Number of sensor outputs the law reads (``n_y``)."""
        return int(self.D_c.shape[1])

    @property
    def n_outputs(self) -> int:
        """Number of actuator commands it drives (``n_c``)."""
        return int(self.D_c.shape[0])

    def transfer(self, s) -> np.ndarray:
        """``K(s) = C_c (s I - A_c)^-1 B_c + D_c``, shape ``s.shape + (n_c, n_y)``."""
        s = np.asarray(s, dtype=complex)
        flat = s.ravel()
        K = np.broadcast_to(self.D_c.astype(complex), (flat.size,) + self.D_c.shape).copy()
        if self.n_states:
            I = np.eye(self.n_states)
            X = np.linalg.solve(flat[:, None, None] * I - self.A_c, np.broadcast_to(self.B_c, (flat.size,) + self.B_c.shape))
            K += self.C_c @ X
        return K.reshape(s.shape + self.D_c.shape)


def static_law(K_g) -> ControlLaw:
    """Zero-order law ``delta_c = K_g y``.

    Parameters
    ----------
    K_g : array_like, shape (n_c, n_y)
        Gains from sensor outputs to actuator commands.

    Raises
    ------
    ValueError
        ``K_g`` not a finite real 2-D array.

    Examples
    --------
    >>> static_law([[0.5]]).D_c
    array([[0.5]])
    """
    K = _real(K_g, "K_g", 2)
    return ControlLaw(np.zeros((0, 0)), np.zeros((0, K.shape[1])), np.zeros((K.shape[0], 0)), K)


def compensator(A_c, B_c, C_c, D_c) -> ControlLaw:
    """Dynamic law ``x_c' = A_c x_c + B_c y``, ``delta_c = C_c x_c + D_c y``.

    Raises
    ------
    ValueError
        Shapes inconsistent (``A_c`` square ``n_x``; ``B_c`` ``(n_x, n_y)``;
        ``C_c`` ``(n_c, n_x)``; ``D_c`` ``(n_c, n_y)``), each named.

    Examples
    --------
    >>> law = compensator([[-1.0]], [[1.0]], [[2.0]], [[0.0]])   # 2 / (s + 1)
    >>> complex(law.transfer(0.0)[0, 0])
    (2+0j)
    """
    A = _real(A_c, "A_c", 2)
    if A.shape[0] != A.shape[1]:
        raise ValueError(f"A_c: must be square, got shape {A.shape}")
    nx = A.shape[0]
    D = _real(D_c, "D_c", 2)
    n_c, n_y = D.shape
    B = _real(B_c, "B_c").reshape(nx, -1) if np.size(B_c) == nx * n_y else _real(B_c, "B_c", 2)
    C = _real(C_c, "C_c").reshape(n_c, nx) if np.size(C_c) == n_c * nx else _real(C_c, "C_c", 2)
    if B.shape != (nx, n_y):
        raise ValueError(f"B_c: shape must be ({nx}, {n_y}) for A_c {A.shape} and D_c {D.shape}, got {B.shape}")
    if C.shape != (n_c, nx):
        raise ValueError(f"C_c: shape must be ({n_c}, {nx}) for A_c {A.shape} and D_c {D.shape}, got {C.shape}")
    return ControlLaw(A, B, C, D)


def _check_law(law, n_c: int, n_y: int) -> ControlLaw:
    if not isinstance(law, ControlLaw):
        raise ValueError("law: must be a ControlLaw (see static_law() and compensator())")
    if law.D_c.shape != (n_c, n_y):
        name = "K_g" if law.n_states == 0 else "D_c"
        raise ValueError(
            f"law: {name} has shape {law.D_c.shape} but the loop needs ({n_c}, {n_y}) "
            f"= (actuators, sensor outputs)"
        )
    return law


# ---------------------------------------------------------------------------
# plant and interconnection
# ---------------------------------------------------------------------------
def _check_sensors(sensors, n: int) -> np.ndarray:
    C_s = _real(sensors, "sensors", 2)
    if C_s.shape[1] != 3 * n or C_s.shape[0] == 0:
        raise ValueError(
            f"sensors: C_s must have shape (n_y, {3 * n}) acting on [xi; xi'; xi''], got {C_s.shape} "
            "(build it with sensor_matrix())"
        )
    return C_s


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
    Mc = np.zeros((n, n_c)) if M_cb is None else _real(M_cb, "M_cb")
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


def _flight(q, V, name_q="q", name_V="V"):
    q = _real(q, name_q)
    V = _real(V, name_V)
    if q.ndim > 1:
        raise ValueError(f"{name_q}: must be a scalar or 1-D, got shape {q.shape}")
    if np.any(q < 0.0):
        raise ValueError(f"{name_q}: dynamic pressure must be non-negative")
    q1 = np.atleast_1d(q)
    V1 = np.atleast_1d(V)
    if V1.ndim != 1 or V1.size not in (1, q1.size):
        raise ValueError(f"{name_V}: must be a scalar or match q's length {q1.size}, got shape {V.shape}")
    if np.any(V1 <= 0.0):
        raise ValueError(f"{name_V}: airspeed must be positive")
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
    broadcast against each other.  Complex coefficients (a complex-step
    derivative) pass through.  Returns ``A_p`` (``bs + (N_p, N_p)``, as
    :func:`~app.numerics.statespace.aeroelastic_state_matrix`) and ``B_u``
    (``bs + (N_p, 3 n_x)``, columns ``[u, u', u'']`` as
    :func:`~app.numerics.statespace.input_matrices`).
    """
    A0, A1, A2, D, E, R = aero
    n = GM.shape[-1]
    m, n_x = R.size, A0.shape[1] - n
    Np = 2 * n + m
    qe, c1e, c2e, vbe = (np.asarray(x)[..., None, None] for x in (q, c1, c2, vb))
    Mbar = GM + c2e * A2[:, :n]  # Eq. 14, M_bar
    blocks = [GK + qe * A0[:, :n], GB + c1e * A1[:, :n], qe * D,
              qe * A0[:, n:], c1e * A1[:, n:], c2e * A2[:, n:] + Mx]
    bs = np.broadcast_shapes(Mbar.shape[:-2], *(x.shape[:-2] for x in blocks))
    rhs = np.concatenate([np.broadcast_to(x, bs + x.shape[-2:]) for x in blocks], axis=-1)
    c2a = np.asarray(c2)
    try:
        if c2a.size > 1 and np.all(c2a == c2a.flat[0]):
            # Matched flight: c2 = rho b^2 / 2 for every q, one M_bar per case.
            S = np.linalg.inv(GM + c2a.flat[0] * A2[:, :n]) @ rhs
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


def _open_loop(system, ctx, q: float, V: float):
    """Plant in series with the actuators at one flight condition: inputs ``[delta_c; w_g3]``, outputs ``y``."""
    s = system
    q = np.float64(q)
    A_p, B_u = _plant_stack(_aero_parts(s), s.GM, s.GB, s.GK, ctx["Mx"], q, *_flight_coeffs(None, s.b, q, np.float64(V)))
    return _open_loop_stack(ctx, A_p, B_u)


def _law_arrays(law: ControlLaw):
    return law.A_c, law.B_c, law.C_c, law.D_c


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

    Examples
    --------
    >>> z = np.zeros((1, 2))
    >>> sys_ = AeroelasticSystem(np.eye(1), [[0.1]], [[1.0]], [[0.0, 1.0]], z, z,
    ...                          np.zeros((1, 0)), np.zeros((0, 2)), np.zeros(0), b=1.0)
    >>> C_s = sensor_matrix(np.eye(1), [Sensor((0,))])
    >>> A, B, C, D = open_loop_system(sys_, 1.0, 1.0, [actuator([1.0], [1.0, 1.0])], C_s)
    >>> A.shape, B.shape, C.shape   # xi, xi', actuator state
    ((3, 3), (3, 1), (1, 3))
    """
    ctx = _setup(system, actuators, sensors, M_cb)
    q1, V1, scalar = _flight(q, V)
    if not scalar:
        raise ValueError("q: open_loop_system takes one flight condition (a scalar q)")
    return _open_loop(system, ctx, float(q1[0]), float(V1[0]))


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

    Examples
    --------
    >>> z = np.zeros((1, 2))
    >>> sys_ = AeroelasticSystem(np.eye(1), [[0.1]], [[1.0]], [[0.0, 1.0]], z, z,
    ...                          np.zeros((1, 0)), np.zeros((0, 2)), np.zeros(0), b=1.0)
    >>> C_s = sensor_matrix(np.eye(1), [Sensor((0,))])
    >>> A, *_ = closed_loop_system(sys_, 1.0, 1.0, [actuator([1.0], [1.0, 1.0])], C_s, static_law([[0.0]]))
    >>> A.shape
    (3, 3)
    """
    ctx = _setup(system, actuators, sensors, M_cb)
    law = _check_law(law, ctx["n_c"], ctx["C_s"].shape[0])
    q1, V1, scalar = _flight(q, V)
    if not scalar:
        raise ValueError("q: closed_loop_system takes one flight condition (a scalar q)")
    return _close(*_open_loop(system, ctx, float(q1[0]), float(V1[0])), ctx["n_c"], law)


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

    Examples
    --------
    >>> z = np.zeros((1, 2))
    >>> sys_ = AeroelasticSystem(np.eye(1), [[0.0]], [[4.0]], [[0.0, 1.0]], z, z,
    ...                          np.zeros((1, 0)), np.zeros((0, 2)), np.zeros(0), b=1.0)
    >>> C_s = sensor_matrix(np.eye(1), [Sensor((0,))])
    >>> A = closed_loop_state_matrix(sys_, [0.0, 1.0], 1.0, [actuator([2.0], [1.0, 2.0])], C_s,
    ...                              static_law([[0.0]]))
    >>> lam = np.linalg.eigvals(A[0])           # zero gain: structure and actuator pole
    >>> np.round(np.sort(lam.real), 12) + 0.0, np.round(np.sort(lam.imag), 12) + 0.0
    (array([-2.,  0.,  0.]), array([-2.,  0.,  2.]))
    """
    ctx = _setup(system, actuators, sensors, M_cb)
    law = _check_law(law, ctx["n_c"], ctx["C_s"].shape[0])
    q1, V1, scalar = _flight(q, V)
    out = _closed_matrix(_aero_parts(system), ctx, _law_arrays(law), system.GM, system.GB, system.GK, ctx["Mx"],
                         q1, *_flight_coeffs(None, system.b, q1, V1))
    return out[0] if scalar else out


# ---------------------------------------------------------------------------
# frequency and time responses
# ---------------------------------------------------------------------------
def _check_abcd(A, B, C, D):
    A = _real(A, "A", 2)
    N = A.shape[0]
    if A.shape != (N, N):
        raise ValueError(f"A: must be square, got shape {A.shape}")
    B = _real(B, "B", 2)
    C = _real(C, "C", 2)
    D = _real(D, "D", 2)
    if B.shape[0] != N:
        raise ValueError(f"B: must have {N} rows, got shape {B.shape}")
    if C.shape[1] != N:
        raise ValueError(f"C: must have {N} columns, got shape {C.shape}")
    if D.shape != (C.shape[0], B.shape[1]):
        raise ValueError(f"D: shape must be ({C.shape[0]}, {B.shape[1]}), got {D.shape}")
    return A, B, C, D


def frequency_response(A, B, C, D, omega) -> np.ndarray:
    """``H(i omega) = C (i omega I - A)^-1 B + D``.

    Parameters
    ----------
    A, B, C, D : array_like
        State-space system (e.g. from :func:`closed_loop_system`).
    omega : array_like, shape (n_w,)
        Frequencies (rad/s), real.

    Returns
    -------
    ndarray, complex, shape (n_w, n_y, n_u)

    Raises
    ------
    ValueError
        Inconsistent shapes, non-finite frequencies, or ``i omega`` an
        eigenvalue of ``A`` (singular resolvent).

    Examples
    --------
    >>> H = frequency_response([[-1.0]], [[1.0]], [[1.0]], [[0.0]], [0.0, 1.0])
    >>> np.round(H[:, 0, 0], 12)
    array([1. +0.j , 0.5-0.5j])
    """
    A, B, C, D = _check_abcd(A, B, C, D)
    w = np.atleast_1d(_real(omega, "omega"))
    if w.ndim != 1:
        raise ValueError(f"omega: must be 1-D, got shape {w.shape}")
    N = A.shape[0]
    H = np.empty((w.size, C.shape[0], B.shape[1]), complex)
    H[:] = D
    if N == 0:
        return H
    I = np.eye(N)
    Bc = B.astype(complex)
    # Chunks bound the memory of the batched solve.
    chunk = max(1, int(2e6 // (N * N + 1)))
    for lo in range(0, w.size, chunk):
        ww = w[lo:lo + chunk]
        M = 1j * ww[:, None, None] * I - A
        try:
            X = np.linalg.solve(M, np.broadcast_to(Bc, (ww.size,) + Bc.shape))
        except np.linalg.LinAlgError as exc:
            raise ValueError("omega: i*omega is an eigenvalue of A (singular resolvent)") from exc
        H[lo:lo + chunk] += C @ X
    return H


def loop_transfer(system, q, V, actuators, sensors, law, omega, *, M_cb=None) -> np.ndarray:
    """Single-loop return ratio ``L(i omega)`` broken at the actuator command.

    With the positive-sign law ``delta_c = K y`` the loop is
    ``L = -K(i omega) G(i omega)`` (negative-feedback convention, closed
    loop ``1 + L = 0``), ``G`` the open-loop transfer from ``delta_c`` to
    ``y``.  Defined for a single loop: one actuator (``n_c = 1``) or one
    sensor (``n_y = 1``, all surfaces commanded from it, where the loop is
    broken at the common command: ``L = -G K``, the same return ratio).

    Parameters
    ----------
    system, q, V, actuators, sensors, law, M_cb :
        As in :func:`closed_loop_system`.
    omega : array_like, shape (n_w,)

    Returns
    -------
    ndarray, complex, shape (n_w,)

    Raises
    ------
    ValueError
        As :func:`closed_loop_system`; ``law`` of more than one loop.

    Examples
    --------
    >>> z = np.zeros((1, 2))
    >>> sys_ = AeroelasticSystem(np.eye(1), [[0.1]], [[1.0]], [[0.0, 1.0]], z, z,
    ...                          np.zeros((1, 0)), np.zeros((0, 2)), np.zeros(0), b=1.0)
    >>> C_s = sensor_matrix(np.eye(1), [Sensor((0,))])
    >>> L = loop_transfer(sys_, 1.0, 1.0, [actuator([1.0], [1.0, 1.0])], C_s, static_law([[-1.0]]), [0.0])
    >>> np.round(L.real, 12)   # G(0) = -q A0_c / GK = -1, K = -1, L = -K G
    array([-1.])
    """
    ctx = _setup(system, actuators, sensors, M_cb)
    law = _check_law(law, ctx["n_c"], ctx["C_s"].shape[0])
    n_c, n_y = law.n_outputs, law.n_inputs
    if n_c != 1 and n_y != 1:
        raise ValueError(f"law: loop margins need a single loop (n_c = 1 or n_y = 1), got ({n_c}, {n_y})")
    q1, V1, scalar = _flight(q, V)
    if not scalar:
        raise ValueError("q: loop_transfer takes one flight condition (a scalar q)")
    A, B, C, D = _open_loop(system, ctx, float(q1[0]), float(V1[0]))
    w = np.atleast_1d(_real(omega, "omega"))
    G = frequency_response(A, B[:, :n_c], C, D[:, :n_c], w)  # (n_w, n_y, n_c)
    K = law.transfer(1j * w)  # (n_w, n_c, n_y)
    L = -(K @ G)[:, 0, 0] if n_c == 1 else -(G @ K)[:, 0, 0]
    return L


@dataclass(frozen=True)
class LoopMargins:
    """Classical stability margins of a single loop ``L(i omega)`` (negative feedback).

    Attributes
    ----------
    gain_margin_db : float
        ``-20 log10 |L|`` at the phase crossover nearest to instability
        (smallest ``|GM|`` in dB); positive: the gain may grow by this much,
        negative: it may shrink by this much.  ``inf`` without a phase
        crossover.
    phase_margin_deg : float
        ``180 + angle L`` (wrapped to ``(-180, 180]``) at the gain crossover
        with the smallest ``|PM|``; ``inf`` without a gain crossover.
    phase_crossover : float
        Frequency (rad/s) of ``gain_margin_db`` (nan if none).
    gain_crossover : float
        Frequency (rad/s) of ``phase_margin_deg`` (nan if none).
    gain_margins_db, phase_crossovers : ndarray
        All phase crossovers (``L`` real negative) and their margins.
    phase_margins_deg, gain_crossovers : ndarray
        All gain crossovers (``|L| = 1``) and their margins.

    The margins are those of the Nyquist plot against ``-1``; they measure
    robustness only when the open loop's unstable poles are accounted for
    (e.g. below the open-loop flutter point).
    """

    gain_margin_db: float
    phase_margin_deg: float
    phase_crossover: float
    gain_crossover: float
    gain_margins_db: np.ndarray
    phase_crossovers: np.ndarray
    phase_margins_deg: np.ndarray
    gain_crossovers: np.ndarray


def _bisect_root(f, a, b, fa, fb, tol):
    """Illinois regula falsi for a bracketed sign change of a real function."""
    side = 0
    for _ in range(200):
        c = (a * fb - b * fa) / (fb - fa) if fb != fa else 0.5 * (a + b)
        if not (min(a, b) < c < max(a, b)):
            c = 0.5 * (a + b)
        fc = f(c)
        if fc == 0.0:
            return c
        if np.sign(fc) == np.sign(fb):
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
        if abs(b - a) <= tol * max(abs(a), abs(b), 1e-300):
            break
    return 0.5 * (a + b) if fa != fb else c


def loop_margins(omega, L) -> LoopMargins:
    """Gain and phase margins of a single loop from ``L(i omega)``.

    Parameters
    ----------
    omega : array_like, shape (n_w,)
        Ascending positive frequencies (rad/s) bracketing the crossovers.
    L : array_like complex, shape (n_w,), or callable
        Loop samples (e.g. :func:`loop_transfer`), negative-feedback
        convention.  A callable ``L(omega_array) -> complex array`` is
        sampled on ``omega`` and every crossover is then located to round-off
        by regula falsi; with samples the crossovers are interpolated linearly
        in ``log omega`` (``log |L|`` for the gain crossover, ``Im L / |L|``
        for the phase crossover), accurate to the grid.

    Returns
    -------
    LoopMargins

    Raises
    ------
    ValueError
        ``omega`` not ascending positive, or ``L`` of the wrong shape.

    Examples
    --------
    >>> w = np.logspace(-2, 2, 400)
    >>> m = loop_margins(w, lambda x: 3.0 / ((1j * x) * (1j * x + 1) * (1j * x + 2)))
    >>> round(m.gain_margin_db, 6), round(m.phase_crossover, 6)   # 20 log10(6/3), sqrt(2)
    (6.0206, 1.414214)
    """
    w = np.atleast_1d(_real(omega, "omega"))
    if w.ndim != 1 or w.size < 2 or np.any(w <= 0) or np.any(np.diff(w) <= 0):
        raise ValueError("omega: need an ascending 1-D array of at least 2 positive frequencies")
    func = L if callable(L) else None
    Ls = np.asarray(func(w) if func else L, dtype=complex)
    if Ls.shape != w.shape:
        raise ValueError(f"L: must have the shape of omega {w.shape}, got {Ls.shape}")
    if not np.all(np.isfinite(Ls)):
        raise ValueError("L: contains non-finite values")
    lw = np.log(w)
    # Gain crossovers: sign changes of log|L|.
    g = np.log(np.maximum(np.abs(Ls), 1e-300))
    gc, pm = [], []
    for i in np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0):
        if func:
            f = lambda x: float(np.log(np.abs(func(np.array([np.exp(x)]))[0])))  # noqa: E731
            x = _bisect_root(f, lw[i], lw[i + 1], g[i], g[i + 1], 1e-14)
            Lx = complex(func(np.array([np.exp(x)]))[0])
        else:
            t = g[i] / (g[i] - g[i + 1])
            x = lw[i] + t * (lw[i + 1] - lw[i])
            ph = np.unwrap(np.angle(Ls[i:i + 2]))
            Lx = np.exp(1j * (ph[0] + t * (ph[1] - ph[0])))
        gc.append(np.exp(x))
        p = 180.0 + np.degrees(np.angle(Lx))
        pm.append((p + 180.0) % 360.0 - 180.0 if p > 180.0 else p)
    # Phase crossovers: L real and negative, i.e. sign changes of Im L where Re L < 0.
    s = Ls.imag / np.abs(np.where(Ls == 0, 1.0, Ls))
    pc, gm = [], []
    for i in np.flatnonzero(np.sign(s[:-1]) * np.sign(s[1:]) < 0):
        if Ls[i].real >= 0 and Ls[i + 1].real >= 0:
            continue
        if func:
            def f(x):
                v = complex(func(np.array([np.exp(x)]))[0])
                return v.imag / max(abs(v), 1e-300)
            x = _bisect_root(f, lw[i], lw[i + 1], s[i], s[i + 1], 1e-14)
            Lx = complex(func(np.array([np.exp(x)]))[0])
            if Lx.real >= 0:
                continue
            mag = abs(Lx)
        else:
            t = s[i] / (s[i] - s[i + 1])
            x = lw[i] + t * (lw[i + 1] - lw[i])
            if (Ls[i].real + t * (Ls[i + 1].real - Ls[i].real)) >= 0:
                continue
            mag = np.exp(g[i] + t * (g[i + 1] - g[i]))
        pc.append(np.exp(x))
        gm.append(-20.0 * np.log10(mag))
    gm_a, pc_a = np.asarray(gm, float), np.asarray(pc, float)
    pm_a, gc_a = np.asarray(pm, float), np.asarray(gc, float)
    if gm_a.size:
        i = int(np.argmin(np.abs(gm_a)))
        GM, wpc = float(gm_a[i]), float(pc_a[i])
    else:
        GM, wpc = float("inf"), float("nan")
    if pm_a.size:
        i = int(np.argmin(np.abs(pm_a)))
        PM, wgc = float(pm_a[i]), float(gc_a[i])
    else:
        PM, wgc = float("inf"), float("nan")
    return LoopMargins(GM, PM, wpc, wgc, gm_a, pc_a, pm_a, gc_a)


def time_response(A, B, C, D, t, u, x0=None):
    """Time response ``x' = A x + B u``, ``y = C x + D u`` by :func:`scipy.signal.lsim`.

    The input is interpolated linearly between samples (exact for
    piecewise-linear inputs).

    Parameters
    ----------
    A, B, C, D : array_like
        State-space system.
    t : array_like, shape (n_t,)
        Equally spaced ascending times starting anywhere.
    u : array_like, shape (n_t, n_u) or (n_t,) for one input
        Input history (e.g. a step command, or :func:`discrete_gust` in the
        gust columns).
    x0 : array_like, shape (N,), optional
        Initial state (default zero).

    Returns
    -------
    y : ndarray, shape (n_t, n_y)
    x : ndarray, shape (n_t, N)

    Raises
    ------
    ValueError
        Inconsistent shapes or a non-uniform time grid.

    Examples
    --------
    >>> t = np.linspace(0.0, 5.0, 501)
    >>> y, _ = time_response([[-1.0]], [[1.0]], [[1.0]], [[0.0]], t, np.ones_like(t))
    >>> round(float(y[-1, 0]), 6)   # 1 - exp(-5)
    0.993262
    """
    A, B, C, D = _check_abcd(A, B, C, D)
    t = np.atleast_1d(_real(t, "t"))
    if t.ndim != 1 or t.size < 2:
        raise ValueError("t: need a 1-D array of at least 2 times")
    dt = np.diff(t)
    if np.any(dt <= 0) or np.ptp(dt) > 1e-9 * abs(dt.mean()) + 1e-12 * max(abs(t[-1]), 1.0):
        raise ValueError("t: times must be ascending and equally spaced")
    U = _real(u, "u")
    if U.ndim == 1:
        U = U[:, None]
    if U.shape != (t.size, B.shape[1]):
        raise ValueError(f"u: shape must be ({t.size}, {B.shape[1]}), got {U.shape}")
    N = A.shape[0]
    X0 = np.zeros(N) if x0 is None else np.atleast_1d(_real(x0, "x0"))
    if X0.shape != (N,):
        raise ValueError(f"x0: shape must be ({N},), got {X0.shape}")
    sysd = scipy.signal.StateSpace(A, B, C, D)
    _, y, x = scipy.signal.lsim(sysd, U, t - t[0], X0=X0, interp=True)
    y = np.asarray(y).reshape(t.size, C.shape[0])
    x = np.asarray(x).reshape(t.size, N)
    return y, x


def discrete_gust(t, *, amplitude: float, duration: float, t0: float = 0.0) -> np.ndarray:
    """Discrete ``1 - cos`` gust ``w_g`` and its two time derivatives.

    ``w_g = (amplitude / 2) (1 - cos(2 pi (t - t0) / duration))`` for
    ``t0 <= t <= t0 + duration``, zero elsewhere; the columns are the
    ``[w_g, w_g', w_g'']`` inputs of one gust column (see
    :func:`open_loop_system`).  For a gust of length ``L_g`` flown at ``V``,
    ``duration = L_g / V``.

    Parameters
    ----------
    t : array_like, shape (n_t,)
    amplitude : float
        Peak value, in the units of the GAF gust column.
    duration : float
        Gust duration, positive.
    t0 : float, optional
        Gust onset.

    Returns
    -------
    ndarray, shape (n_t, 3)

    Raises
    ------
    ValueError
        Non-finite arguments or a non-positive ``duration``.

    Examples
    --------
    >>> discrete_gust([0.0, 0.5, 1.0], amplitude=2.0, duration=1.0)[:, 0]
    array([0., 2., 0.])
    """
    t = np.atleast_1d(_real(t, "t"))
    amp = float(_real(amplitude, "amplitude"))
    T = float(_real(duration, "duration"))
    t0 = float(_real(t0, "t0"))
    if T <= 0:
        raise ValueError(f"duration: must be positive, got {duration}")
    w = 2.0 * np.pi / T
    tau = t - t0
    on = (tau >= 0.0) & (tau <= T)
    out = np.zeros(t.shape + (3,))
    out[on, 0] = 0.5 * amp * (1.0 - np.cos(w * tau[on]))
    out[on, 1] = 0.5 * amp * w * np.sin(w * tau[on])
    out[on, 2] = 0.5 * amp * w * w * np.cos(w * tau[on])
    return out


# ---------------------------------------------------------------------------
# closed-loop flutter search
# ---------------------------------------------------------------------------
def _complex_step(build, q, c1, c2, vb, dc1, dc2, dvb):
    """``A`` and ``dA/dq`` along the sweep from one complex evaluation of ``build(q, c1, c2, vb)``.

    The closed-loop matrix is analytic in the flight coefficients (sums,
    products, solves and inverses), so ``A(q + i h) = A + i h A' + O(h^2)``
    gives the derivative to round-off, with no difference cancellation.
    """
    h = 1e-20 * np.maximum(np.abs(q), 1.0)
    Z = build(q + 1j * h, c1 + 1j * h * dc1, c2 + 1j * h * dc2, vb + 1j * h * dvb)
    return np.ascontiguousarray(Z.real), Z.imag / h[:, None, None]


def _assign_roots(ref: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per row, the column of ``w`` that carries each root of ``ref``, shape (E, N).

    Nearest root on the scale of the reference root (floored near 0); rows
    where that is not one-to-one get the optimal assignment.
    """
    mag = np.abs(ref)
    scale = np.maximum(mag, 1e-3 * np.maximum(mag.max(axis=1, keepdims=True), 1e-300))
    C = np.abs(ref[:, :, None] - w[:, None, :]) / scale[:, :, None]
    j = C.argmin(axis=2)
    for e in np.flatnonzero(~np.all(np.sort(j, axis=1) == np.arange(w.shape[1]), axis=1)):
        r, c = linear_sum_assignment(C[e])
        j[e, r] = c
    return j


def _extra_poles(ctx, law: ControlLaw):
    """Open-loop actuator and controller poles with their branch kinds."""
    acts = np.concatenate([a.poles for a in ctx["acts"]]).astype(complex)
    ctrl = np.linalg.eigvals(law.A_c).astype(complex) if law.n_states else np.zeros(0, complex)
    return np.concatenate([acts, ctrl]), ["actuator"] * acts.size + ["controller"] * ctrl.size


@dataclass
class _ClosedLoopSweep(_Sweep):
    """The closed-loop matrix along a flight-condition sweep, in the interface of the open-loop tracker.

    :mod:`app.numerics.flutter` tracks it, locates its crossings (Newton
    with the complex-step ``dA/dq``) and names its branches through
    :meth:`identify`: the open-loop structural and lag names of Eq. 14 plus
    the actuator and controller poles, carried over to the closed-loop roots
    at the reference point by nearest-root assignment.
    """

    ctx: dict = field(default_factory=dict)
    law: ControlLaw | None = None
    method: ClassVar[str] = "closed-loop state-space"

    @property
    def N(self) -> int:
        return self.system.n_states + self.ctx["act"][0].shape[0] + self.law.n_states

    def _build(self, q, c1, c2, vb):
        s = self.system
        return _closed_matrix(_aero_parts(s), self.ctx, _law_arrays(self.law), s.GM, s.GB, s.GK, self.ctx["Mx"],
                              q, c1, c2, vb)

    def matrices(self, q) -> np.ndarray:
        q = np.atleast_1d(np.asarray(q, dtype=float))
        return self._build(q, *_flight_coeffs(self.rho, self.system.b, q, self.V(q)))

    def paired(self, idx, q):
        return self.matrices(q)

    def paired_d(self, idx, q):
        q = np.atleast_1d(np.asarray(q, dtype=float))
        V, b = self.V(q), self.system.b
        return _complex_step(self._build, q, *_flight_coeffs(self.rho, b, q, V), *_dcoeffs(self.rho, b, V))

    def identify(self, q_ref: float, w: np.ndarray):
        ol = _Sweep(self.system, self.V_fixed, self.rho)
        w_ol = ol.eigvals(np.array([q_ref]))[0]
        infos_ol, order_ol, _ = _identify(ol, q_ref, w_ol)
        extra, kinds = _extra_poles(self.ctx, self.law)
        col = _assign_roots(np.concatenate([w_ol[order_ol], extra])[None], w[None])[0]
        infos = [BranchInfo(j, i.kind, i.mode, i.lag, complex(w[col[j]]), i.omega0, i.upper)
                 for j, i in enumerate(infos_ol)]
        for kind, p in zip(kinds, extra):
            j = len(infos)
            infos.append(BranchInfo(j, kind, None, None, complex(w[col[j]]), float(abs(p)), bool(p.imag >= 0)))
        origin = None
        if self.rho is not None:
            z = np.zeros(1)
            w0 = np.linalg.eigvals(self._build(z, z, np.full(1, 0.5 * self.rho * self.system.b ** 2), z))[0]
            origin = w0[_assign_roots(w[None], w0[None])[0]]
        return infos, col, origin


@dataclass
class _ClosedLoopBatch(_Batch):
    """Closed-loop matrices of many structural variations (and their laws), for :func:`flutter_sweep`'s core.

    Branch columns are those of the open-loop batch (structural pairs by
    mode, then lags) followed by the actuator and controller poles.
    """

    aero: tuple = ()
    ctx: dict = field(default_factory=dict)
    Mx: np.ndarray | None = None  # (N_var, n, n_x) inertial coupling of the input columns (Eq. 11)
    law: tuple = ()  # (A_c, B_c, C_c, D_c), each (N_var, ...)
    poles: np.ndarray | None = None  # (N_var, n_act + n_k) open-loop actuator and controller poles

    @property
    def N(self) -> int:
        return 2 * self.n + self.R.size + self.poles.shape[1]

    def _at(self, sel, q, c1, c2, vb):
        law = tuple(x[sel] for x in self.law)
        return _closed_matrix(self.aero, self.ctx, law, self.GM[sel], self.GB[sel], self.GK[sel], self.Mx[sel],
                              q, c1, c2, vb)

    def grid(self, q):
        q = np.asarray(q, dtype=float)
        return self._at((slice(None), None), q, *self._coeffs(q))

    def pairs(self, var, q):
        q = np.asarray(q, dtype=float)
        return self._at(var, q, *self._coeffs(q))

    def pairs_d(self, var, q):
        q = np.asarray(q, dtype=float)

        def build(q_, c1, c2, vb):
            return self._at(var, q_, c1, c2, vb)

        return _complex_step(build, q, *self._coeffs(q), *_dcoeffs(self.rho, self.b, self.V(q)))

    def subset(self, sl) -> "_ClosedLoopBatch":
        return _ClosedLoopBatch(self.GM[sl], self.GB[sl], self.GK[sl], self.A0s, self.A1s, self.A2s, self.D, self.Es,
                                self.R, self.b, self.V_fixed, self.rho, aero=self.aero, ctx=self.ctx, Mx=self.Mx[sl],
                                law=tuple(x[sl] for x in self.law), poles=self.poles[sl])

    def identify(self, q_ref: float) -> np.ndarray:
        ref = np.concatenate([_identify_batch(self, q_ref)[0], self.poles], axis=1)
        W = np.linalg.eigvals(self.grid(np.array([q_ref])))[:, 0]
        return np.take_along_axis(W, _assign_roots(ref, W), axis=1)

    def origin(self, W0: np.ndarray) -> np.ndarray:
        z = np.zeros(1)
        A = self._at((slice(None), None), z, z, np.full(1, 0.5 * self.rho * self.b ** 2), z)[:, 0]
        w0 = np.linalg.eigvals(A)
        return np.take_along_axis(w0, _assign_roots(W0, w0), axis=1)


def closed_loop_flutter(system, actuators, sensors, law, q_range=None, *, V_range=None,
                        condition: str = "nonmatched", V=None, rho=None, M_cb=None,
                        n_points: int = _N_POINTS, max_points: int | None = None,
                        q_rtol: float = 1e-8) -> FlutterResult:
    """Closed-loop flutter and divergence: every crossing of the imaginary axis.

    The open-loop search of :func:`app.numerics.flutter.flutter_search` on
    :func:`closed_loop_state_matrix`: the root locus is tracked from
    ``q = 0`` (matched: a tiny ``q``) with stacked eigenvalues, quadratic
    branch predictions and the close-pair resolution, unclear steps split;
    every sign change of a branch's real part is located by safeguarded
    Newton iterations with the exact eigenvalue derivative (the matrix
    derivative by complex step) to ``|dq| / q <= q_rtol``.  Closed loops may
    have several crossings (the paper's decoupled closed-loop case has two).

    Parameters
    ----------
    system, actuators, sensors, law, M_cb :
        As in :func:`closed_loop_system`.
    q_range : (float, float), optional
        Dynamic-pressure range whose crossings are reported.
    V_range : (float, float), optional
        Matched conditions only: airspeed range instead of ``q_range``.
    condition : {"nonmatched", "matched"}
        Fixed ``V`` with variable ``q`` (the paper's root loci) or fixed
        ``rho`` with ``q = rho V^2 / 2``.
    V, rho : float, optional
        Airspeed (non-matched) or density (matched).
    n_points : int, optional
        Initial uniform grid (in ``q``, or ``V`` when matched).
    max_points : int, optional
        Cap on the refined grid (default ``20 n_points``).
    q_rtol : float, optional
        Relative tolerance on the crossing dynamic pressure.

    Returns
    -------
    FlutterResult
        ``crossings`` ordered by ``q`` (``method="closed-loop state-space"``;
        ``mode`` is the structural mode number of the branch, ``branch_kind``
        one of ``structural, lag, actuator, controller``), ``spurious`` those
        outside ``system.k_range``, and the tracked ``root_locus``.

    Raises
    ------
    ValueError
        Invalid arguments (as :func:`closed_loop_system`, plus the sweep's).

    Examples
    --------
    >>> GM, GB, GK = np.eye(2), 0.02 * np.eye(2), np.diag([1.0, 4.0])
    >>> A0 = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 1.0]])
    >>> z = np.zeros((2, 3))
    >>> sys_ = AeroelasticSystem(GM, GB, GK, A0, z, z, np.zeros((2, 0)), np.zeros((0, 3)),
    ...                          np.zeros(0), b=1.0)
    >>> C_s = sensor_matrix(np.eye(2), [Sensor((0,))])
    >>> res = closed_loop_flutter(sys_, [actuator([4.0], [1.0, 4.0])], C_s, static_law([[0.0]]),
    ...                           (0.0, 3.0), V=1.0)
    >>> round(res.flutter.q, 4)   # zero gain: the open-loop sqrt(0.02^2 * 2.5 + 1.5^2)
    1.5003
    """
    ctx = _setup(system, actuators, sensors, M_cb)
    law = _check_law(law, ctx["n_c"], ctx["C_s"].shape[0])
    base = _sweep_from_args(system, condition, V, rho)
    sweep = _ClosedLoopSweep(system, base.V_fixed, base.rho, ctx=ctx, law=law)
    q_lo, q_hi = _q_bounds(sweep, q_range, V_range)
    max_points = 20 * int(n_points) if max_points is None else max_points
    _check_counts(n_points, max_points, q_rtol)
    locus, W, idx = _locus(sweep, q_lo, q_hi, int(n_points), int(max_points))
    valid, spurious = _crossings_on_locus(sweep, locus, W, idx, q_lo, q_hi, float(q_rtol))
    return FlutterResult(crossings=valid, spurious=spurious, root_locus=locus)


def closed_loop_flutter_sweep(GM, GB, GK, A0, A1, A2, D, E, R, b, actuators, sensors, law, q_range=None, *,
                              M_cb=None, V_range=None, condition: str = "nonmatched", V=None, rho=None,
                              k_range=None, n_points: int = _N_POINTS_SWEEP, q_rtol: float = 1e-6,
                              workers: int | None = None) -> FlutterSweepResult:
    """Closed-loop flutter and divergence boundaries of many structural variations at once.

    :func:`app.numerics.flutter.flutter_sweep` on the closed-loop matrices:
    every variation ``i`` has its own ``GM[i], GB[i], GK[i]`` (Eqs. 16, 17,
    21), control mass coupling ``M_cb[i]`` (Eq. 11 with ``Delta M_ba``) and,
    for gain-scheduled laws, its own law; actuators and sensors are shared.
    Eigenvalues of all variations at all grid points come from stacked
    calls, tracking is vectorized over the variations and only the crossings
    that decide each answer are located (Newton with the complex-step
    ``dA/dq``).  Per variation the answer is the one
    :func:`closed_loop_flutter` gives.

    Parameters
    ----------
    GM, GB, GK : array_like, shape (N_var, n, n) or (n, n)
        Structural matrices of each variation.
    A0, A1, A2, D, E, R, b :
        Shared Eq. 13 approximation (columns ``[modes | controls | gusts]``)
        and semichord.
    actuators, sensors :
        As in :func:`closed_loop_system`.
    law : ControlLaw or sequence of ControlLaw
        One law for all variations, or one per variation (equal shapes).
    q_range, V_range, condition, V, rho, k_range, n_points, q_rtol, workers :
        As in :func:`~app.numerics.flutter.flutter_sweep`.
    M_cb : array_like, shape (n, n_c) or (N_var, n, n_c), optional
        Control mass coupling of the basic modes, shared or per variation.

    Returns
    -------
    FlutterSweepResult
        ``mode`` and ``mode_D`` are -1 for lag, actuator and controller
        branches.

    Raises
    ------
    ValueError
        As :func:`closed_loop_system` and
        :func:`~app.numerics.flutter.flutter_sweep`; ``law`` or ``M_cb`` of
        the wrong count or shape.

    Examples
    --------
    >>> GK = np.stack([np.diag([1.0, 4.0]), np.diag([1.0, 6.25])])
    >>> A0 = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 1.0]])
    >>> z = np.zeros((2, 3))
    >>> C_s = sensor_matrix(np.eye(2), [Sensor((0,))])
    >>> res = closed_loop_flutter_sweep(np.eye(2), 0.02 * np.eye(2), GK, A0, z, z, np.zeros((2, 0)),
    ...                                 np.zeros((0, 3)), np.zeros(0), 1.0, [actuator([4.0], [1.0, 4.0])],
    ...                                 C_s, static_law([[0.0]]), (0.0, 5.0), V=1.0)
    >>> np.round(res.q_F, 4)      # zero gain: the open-loop boundaries
    array([1.5003, 2.6253])
    """
    bt = _sweep_inputs(GM, GB, GK, A0, A1, A2, D, E, R, b, condition, V, rho)
    nv, n = bt.GM.shape[0], bt.n
    aero = _aero(A0, A1, A2, D, E, R, n)
    system0 = AeroelasticSystem(bt.GM[0], bt.GB[0], bt.GK[0], *aero, b=bt.b)
    n_c = len(actuators) if not isinstance(actuators, Actuator) else 1
    if M_cb is None:
        Mc = np.zeros((nv, n, n_c))
    else:
        Mc = _real(M_cb, "M_cb")
        if Mc.ndim == 2:
            Mc = np.broadcast_to(Mc, (nv,) + Mc.shape)
        if Mc.shape != (nv, n, n_c):
            raise ValueError(f"M_cb: shape must be ({n}, {n_c}) or ({nv}, {n}, {n_c}), got {Mc.shape}")
    # Every non-zero coupling of any variation sets the relative degree the actuators need.
    ctx = _setup(system0, actuators, sensors, np.abs(Mc).max(axis=0))
    laws = [law] * nv if isinstance(law, ControlLaw) else list(law)
    if len(laws) != nv:
        raise ValueError(f"law: one ControlLaw or one per variation ({nv}), got {len(laws)}")
    laws = [_check_law(lw, n_c, ctx["C_s"].shape[0]) for lw in laws]
    if len({lw.n_states for lw in laws}) != 1:
        raise ValueError("law: the laws of a sweep must have the same number of compensator states")
    law_arrays = tuple(np.stack([getattr(lw, f) for lw in laws]) for f in ("A_c", "B_c", "C_c", "D_c"))
    Mx = np.zeros((nv, n, aero[0].shape[1] - n))
    Mx[:, :, :n_c] = Mc
    poles = np.stack([_extra_poles(ctx, lw)[0] for lw in laws]) if laws[0].n_states else \
        np.broadcast_to(_extra_poles(ctx, laws[0])[0], (nv, ctx["act"][0].shape[0]))
    cb = _ClosedLoopBatch(bt.GM, bt.GB, bt.GK, bt.A0s, bt.A1s, bt.A2s, bt.D, bt.Es, bt.R, bt.b, bt.V_fixed, bt.rho,
                          aero=aero, ctx=ctx, Mx=Mx, law=law_arrays, poles=poles)
    q_lo, q_hi = _q_bounds(cb, q_range, V_range)
    _check_counts(n_points, None, q_rtol)
    return _sweep_parallel(cb, q_lo, q_hi, _k_range(k_range), int(n_points), float(q_rtol), workers)
