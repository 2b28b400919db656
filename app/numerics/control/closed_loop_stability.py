"""Closed-loop flutter and divergence: the trackers of :mod:`app.numerics.stability` on the closed-loop matrix.

That matrix is Eq. 14 augmented by actuator and control states (:mod:`.loop`).

:func:`closed_loop_flutter` and :func:`closed_loop_flutter_sweep` track its
roots over flight conditions and structural variations (stacked by
:func:`~.loop._closed_matrix` on the loop without the actuator states the
law cannot excite, :func:`~.loop._reduce_actuators`; matched flight without
actuator feed-through from the affine terms of :func:`~.loop._affine_terms`,
which also give the exact ``q``-derivative for the Newton location, else
that derivative by complex step).  They return the same public records
(:class:`~app.numerics.stability.FlutterResult`,
:class:`~app.numerics.stability.Crossing`,
:class:`~app.numerics.stability.RootLocus`,
:class:`~app.numerics.stability.FlutterSweepResult`), with branches named
``structural``, ``lag``, ``actuator`` or ``controller`` by their ``q = 0``
roots.  Identical actuators fed one command keep the poles of their
uncontrollable difference modes at every ``q``; the tracker treats such
stationary roots as nobody's competitor.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..stability.branches import _identify, _identify_batch
from ..stability.continuation import _sweep_continued
from ..stability.crossing import _crossings_on_locus, _start_roots
from ..stability.path import _check_counts, _dcoeffs, _flight_coeffs, _q_bounds
from ..stability.results import BranchInfo, FlutterResult, FlutterSweepResult
from ..stability.search import _N_POINTS
from ..stability.stacks import _Batch, _Sweep, _sweep_from_args, _sweep_inputs
from ..stability.sweep import _N_POINTS_SWEEP, _k_range, _sweep_parallel
from ..stability.tracking import _locus
from ..statespace import AeroelasticSystem, _aero, _real_array
from .blocks import Actuator, ControlLaw, _check_law, _law_arrays
from .loop import (
    _aero_parts,
    _affine_dq,
    _affine_matrix,
    _affine_terms,
    _closed_matrix,
    _command_groups,
    _reduce_actuators,
    _setup,
    _setup_loop,
)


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
    acts = np.concatenate([np.zeros(0, complex)] + [a.poles for a in ctx["acts"]]).astype(complex)
    ctrl = np.linalg.eigvals(law.A_c).astype(complex) if law.n_states else np.zeros(0, complex)
    return np.concatenate([acts, ctrl]), ["actuator"] * acts.size + ["controller"] * ctrl.size


@dataclass
class _ClosedLoopSweep(_Sweep):
    """The closed-loop matrix along a flight-condition sweep, in the interface of the open-loop tracker.

    :mod:`app.numerics.stability` tracks it, locates its crossings (Newton
    with the exact ``dA/dq``) and names its branches through
    :meth:`identify`: the open-loop structural and lag names of Eq. 14 plus
    the actuator and controller poles, carried over to the closed-loop roots
    at the reference point by nearest-root assignment.

    The matrices are those of the loop without the actuator states the law
    cannot excite (:func:`~.loop._reduce_actuators`, ``red``); their roots
    ``fixed`` never move and are appended to every eigenvalue set, so the
    tracker sees every closed-loop root (and leaves those out as
    stationary).  Matched flight with no actuator feed-through assembles
    them from the affine terms (:func:`~.loop._affine_terms`), which also
    give ``dA/dq``; otherwise the full assembly, ``dA/dq`` by complex step.
    """

    ctx: dict = field(default_factory=dict)
    law: ControlLaw | None = None
    red: dict = field(default_factory=dict)
    fixed: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    terms: np.ndarray | None = None
    method: ClassVar[str] = "closed-loop state-space"

    def __post_init__(self):
        s = self.system
        if self.rho is not None:
            self.terms = _affine_terms(_aero_parts(s), self.red, _law_arrays(self.law), s.GM, s.GB, s.GK,
                                       self.ctx["Mx"], 0.5 * self.rho * s.b ** 2)

    @property
    def N(self) -> int:
        """States of the matrices the crossings are located on (the stationary ones left out)."""
        return self.system.n_states + self.red["act"][0].shape[0] + self.law.n_states

    def assembly(self, groups: np.ndarray):
        """The case's closed-loop matrix as a function of ``q`` and of its parts, for the crossings'
        eigenvector perturbations (:func:`~.closed_loop_sensitivity.closed_loop_perturbation`); it
        shares this sweep's affine terms.  ``groups`` are the actuator groups ``red`` was reduced by."""
        from .closed_loop_sensitivity import _Assembly

        asm = _Assembly(self.system, self.red, _law_arrays(self.law), self.rho, self.V_fixed,
                        tuple(int(g) for g in groups) if self.fixed.size else None,
                        self.ctx if self.fixed.size else None)
        asm.__dict__["terms"] = self.terms  # the cached property, computed once for both
        return asm

    def _build(self, q, c1, c2, vb):
        s = self.system
        return _closed_matrix(_aero_parts(s), self.red, _law_arrays(self.law), s.GM, s.GB, s.GK, self.ctx["Mx"],
                              q, c1, c2, vb)

    def matrices(self, q) -> np.ndarray:
        q = np.atleast_1d(np.asarray(q, dtype=float))
        c1, c2, vb = _flight_coeffs(self.rho, self.system.b, q, self.V(q))
        if self.terms is not None:
            return _affine_matrix(self.terms, q, c1, vb)
        return self._build(q, c1, c2, vb)

    def _with_fixed(self, w: np.ndarray) -> np.ndarray:
        return np.concatenate([w, np.broadcast_to(self.fixed, w.shape[:-1] + self.fixed.shape)], axis=-1)

    def eigvals(self, q):
        """Every closed-loop root at ``q``: the reduced matrix's, then the stationary actuator roots."""
        return self._with_fixed(super().eigvals(q))

    def paired(self, idx, q):
        return self.matrices(q)

    def paired_d(self, idx, q):
        q = np.atleast_1d(np.asarray(q, dtype=float))
        V, b = self.V(q), self.system.b
        if self.terms is not None:
            dc1, _dc2, dvb = _dcoeffs(self.rho, b, V)
            return self.matrices(q), _affine_dq(self.terms, dc1, dvb)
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
            # V = 0: q = c1 = V/b = 0.
            w0 = self._with_fixed(np.linalg.eigvals(self.matrices(np.zeros(1)))[0])
            origin = w0[_assign_roots(w[None], w0[None])[0]]
        return infos, col, origin


@dataclass
class _ClosedLoopBatch(_Batch):
    """Closed-loop matrices of many structural variations (and their laws), for :func:`flutter_sweep`'s core.

    Branch columns are those of the open-loop batch (structural pairs by
    mode, then lags) followed by the actuator and controller poles that
    move: ``ctx`` is the loop without the actuator states the laws cannot
    excite (:func:`~.loop._reduce_actuators`, the same for every variation),
    whose roots never cross.  Matched flight with no actuator feed-through
    assembles the matrices of a batch's every grid point from affine terms
    (:func:`~.loop._affine_terms`, computed on the first :meth:`grid`).
    """

    aero: tuple = ()
    ctx: dict = field(default_factory=dict)
    Mx: np.ndarray | None = None  # (N_var, n, n_x) inertial coupling of the input columns (Eq. 11)
    law: tuple = ()  # (A_c, B_c, C_c, D_c), each (N_var, ...)
    poles: np.ndarray | None = None  # (N_var, n_act + n_k) open-loop poles of the actuators that move, controller
    terms: np.ndarray | None = None  # (N_var, 4, N, N) affine terms, or None

    @property
    def N(self) -> int:
        return 2 * self.n + self.R.size + self.poles.shape[1]

    def _at(self, sel, q, c1, c2, vb):
        if self.terms is not None:
            return _affine_matrix(self.terms[sel], q, c1, vb)
        law = tuple(x[sel] for x in self.law)
        return _closed_matrix(self.aero, self.ctx, law, self.GM[sel], self.GB[sel], self.GK[sel], self.Mx[sel],
                              q, c1, c2, vb)

    def grid(self, q):
        q = np.asarray(q, dtype=float)
        if self.terms is None and self.rho is not None and q.size > 1:
            # Every variation at every point: the affine terms pay for themselves.
            self.terms = _affine_terms(self.aero, self.ctx, self.law, self.GM, self.GB, self.GK, self.Mx,
                                       0.5 * self.rho * self.b ** 2)
        return self._at((slice(None), None), q, *self._coeffs(q))

    def pairs(self, var, q):
        q = np.asarray(q, dtype=float)
        return self._at(var, q, *self._coeffs(q))

    def pairs_d(self, var, q):
        q = np.asarray(q, dtype=float)
        if self.terms is not None:
            dc1, _dc2, dvb = _dcoeffs(self.rho, self.b, self.V(q))
            return self.pairs(var, q), _affine_dq(self.terms[var], dc1, dvb)

        def build(q_, c1, c2, vb):
            return self._at(var, q_, c1, c2, vb)

        return _complex_step(build, q, *self._coeffs(q), *_dcoeffs(self.rho, self.b, self.V(q)))

    def subset(self, sl) -> "_ClosedLoopBatch":
        return _ClosedLoopBatch(self.GM[sl], self.GB[sl], self.GK[sl], self.A0s, self.A1s, self.A2s, self.D, self.Es,
                                self.R, self.b, self.V_fixed, self.rho, aero=self.aero, ctx=self.ctx, Mx=self.Mx[sl],
                                law=tuple(x[sl] for x in self.law), poles=self.poles[sl],
                                terms=None if self.terms is None else self.terms[sl])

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
                        q_rtol: float = 1e-8, exact_branches: bool = False, keep: dict | None = None,
                        seed_grid=None) -> FlutterResult:
    """Closed-loop flutter and divergence: every crossing of the imaginary axis.

    The open-loop search of :func:`app.numerics.stability.flutter_search` on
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
    exact_branches : bool, optional
        As in :func:`app.numerics.stability.find_crossings`: resolve every
        step of the returned locus (it is drawn or returned), not only those
        that can decide a crossing.
    keep : dict, optional
        Receives ``"assembly"``: the case's closed-loop matrix as a function
        of ``q`` and of its parts, which
        :func:`~.closed_loop_sensitivity.closed_loop_perturbation` takes
        (``assembly=``) instead of setting the same loop up again.
    seed_grid : array_like, optional
        As in :func:`app.numerics.stability.find_crossings`: points added to
        the initial grid (a related case's refined grid).

    Returns
    -------
    FlutterResult
        ``crossings`` ordered by ``q`` (``method="closed-loop state-space"``;
        ``mode`` is the structural mode number of the branch, ``branch_kind``
        one of ``structural, lag, actuator, controller``), ``spurious`` those
        outside ``system.k_range``, the tracked ``root_locus`` and ``unstable_at_start`` (roots unstable at the range's low end).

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
    >>> from app.numerics.control import Sensor, actuator, sensor_matrix, static_law
    >>> C_s = sensor_matrix(np.eye(2), [Sensor((0,))])
    >>> res = closed_loop_flutter(sys_, [actuator([4.0], [1.0, 4.0])], C_s, static_law([[0.0]]),
    ...                           (0.0, 3.0), V=1.0)
    >>> round(res.flutter.q, 4)   # zero gain: the open-loop sqrt(0.02^2 * 2.5 + 1.5^2)
    1.5003
    """
    ctx, law = _setup_loop(system, actuators, sensors, law, M_cb)
    base = _sweep_from_args(system, condition, V, rho)
    groups = _command_groups(ctx["acts"], _law_arrays(law))
    red, fixed = _reduce_actuators(ctx, groups)
    sweep = _ClosedLoopSweep(system, base.V_fixed, base.rho, ctx=ctx, law=law, red=red, fixed=fixed)
    if keep is not None:
        keep["assembly"] = sweep.assembly(groups)
    q_lo, q_hi = _q_bounds(sweep, q_range, V_range)
    max_points = 20 * int(n_points) if max_points is None else max_points
    _check_counts(n_points, max_points, q_rtol)
    locus, W, idx = _locus(sweep, q_lo, q_hi, int(n_points), int(max_points), exact=bool(exact_branches),
                           seed_grid=seed_grid)
    valid, spurious = _crossings_on_locus(sweep, locus, W, idx, q_lo, q_hi, float(q_rtol))
    return FlutterResult(crossings=valid, spurious=spurious, root_locus=locus,
                         unstable_at_start=_start_roots(sweep, locus, W, q_lo))


def closed_loop_flutter_sweep(GM, GB, GK, A0, A1, A2, D, E, R, b, actuators, sensors, law, q_range=None, *,
                              M_cb=None, V_range=None, condition: str = "nonmatched", V=None, rho=None,
                              k_range=None, n_points: int = _N_POINTS_SWEEP, q_rtol: float = 1e-6,
                              workers: int | None = None, continuation: bool = True) -> FlutterSweepResult:
    """Closed-loop flutter and divergence boundaries of many structural variations at once.

    :func:`app.numerics.stability.flutter_sweep` on the closed-loop matrices:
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
    q_range, V_range, condition, V, rho, k_range, n_points, q_rtol, workers, continuation :
        As in :func:`~app.numerics.stability.flutter_sweep`.  The
        continuation along the sweep applies to a law shared by every
        variation; a law per variation (a gain schedule) tracks every one.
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
        :func:`~app.numerics.stability.flutter_sweep`; ``law`` or ``M_cb`` of
        the wrong count or shape.

    Examples
    --------
    >>> GK = np.stack([np.diag([1.0, 4.0]), np.diag([1.0, 6.25])])
    >>> A0 = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 1.0]])
    >>> z = np.zeros((2, 3))
    >>> from app.numerics.control import Sensor, actuator, sensor_matrix, static_law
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
        Mc = _real_array(M_cb, "M_cb")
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
    q_lo, q_hi = _q_bounds(bt, q_range, V_range)
    _check_counts(n_points, None, q_rtol)
    # Variations whose laws excite the same actuator states share one reduced loop; each group is swept on
    # its own, so a variation's answer depends on its own law alone.
    sigs, which = np.unique(_command_groups(ctx["acts"], law_arrays), axis=0, return_inverse=True)
    which = which.reshape(-1)
    parts = []
    for g, groups in enumerate(sigs):
        sel = np.flatnonzero(which == g)
        red, _ = _reduce_actuators(ctx, tuple(int(x) for x in groups))
        arrays = tuple(x[sel] for x in law_arrays)
        poles = np.stack([_extra_poles(red, laws[i])[0] for i in sel]) if laws[0].n_states else \
            np.broadcast_to(_extra_poles(red, laws[0])[0], (sel.size, red["act"][0].shape[0]))
        cb = _ClosedLoopBatch(bt.GM[sel], bt.GB[sel], bt.GK[sel], bt.A0s, bt.A1s, bt.A2s, bt.D, bt.Es, bt.R, bt.b,
                              bt.V_fixed, bt.rho, aero=aero, ctx=red, Mx=Mx[sel], law=arrays, poles=poles)
        run = _sweep_continued if continuation and isinstance(law, ControlLaw) else _sweep_parallel
        parts.append((sel, run(cb, q_lo, q_hi, _k_range(k_range), int(n_points), float(q_rtol), workers)))
    if len(parts) == 1:
        return parts[0][1]
    res = parts[0][1]
    out = {}
    for f in dataclasses.fields(res):
        v = getattr(res, f.name)
        if f.name in ("q", "q_rtol"):
            out[f.name] = v
            continue
        out[f.name] = np.empty(nv, np.asarray(v).dtype)
        for sel, r in parts:
            out[f.name][sel] = getattr(r, f.name)
    return FlutterSweepResult(**out)
