"""Root loci and stability boundaries of the Eq. 14 state-space model.

"A root locus analysis of the system matrix of Eq. (14) with variable
dynamic pressure yields the open-loop flutter q_F at which a branch crosses
to the right side of the Laplace domain at s = i omega_F" (Karpel &
Wieseman 1994).  This module

* solves the eigenvalues of Eq. 14 on a stack of dynamic pressures (one
  batched :func:`numpy.linalg.eigvals`; no eigenvectors of the full
  system are needed for tracking),
* follows every root along the sweep (root-locus branch tracking): each
  branch is predicted at the next point by quadratic extrapolation over
  the previous points (in ``V`` for matched flight, where the lag roots
  ``(V/b) R`` grow linearly from a virtual point at ``V = 0``) and matched
  to its nearest root, all steps of a pass at once.  Where two roots come
  close (a coalescence or a veering: a branch point of ``lambda(q)`` just
  off the real axis) single-branch predictions fail but the pair's mean
  and squared half-difference stay analytic, so the pair is assigned by
  continuing the square root of their interpolant across the step.  Moving
  real roots are matched in their order along the axis when no pair leaves
  or reaches it (real roots cannot pass without colliding); coincident
  roots (Roger's lags, repeated per mode) are interchangeable; stationary
  roots (present at every point, e.g. the uncontrollable modes of identical
  actuators fed one command) are left out of the matching.  Only steps
  still unclear are split (midpoint eigenvalues of all of them in one call,
  level by level),
* names each branch by its ``q = 0`` root: structural branches by mode
  number (ascending undamped natural frequency of ``GK, GM``, Eq. 23),
  aerodynamic lag branches by their lag root ``(V/b) R_j``,
* locates every crossing of the imaginary axis on the tracked branch's real
  part by safeguarded Newton iterations with the exact eigenvalue
  derivative (left/right eigenvectors and ``dA/dq`` of Eq. 14), all
  crossings at once, the branch continued by shifted inverse /
  Rayleigh-quotient iteration on the single root: flutter (complex pair),
  divergence (a real root through ``s = 0``), in both directions; the
  derivative at the crossing is the reported slope,
* sweeps many structural variations (Eqs. 16, 17, 21) sharing one Eq. 13
  aerodynamic model at once (:func:`flutter_sweep`): stacked eigenvalues,
  tracking vectorized over the variations, and only the crossings that
  decide each variation's answer located (the others are counted from
  their brackets).

The :class:`Crossing` record is shared with the p-k method
(:mod:`app.numerics.pk`).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from .statespace import (
    AeroelasticSystem,
    FlightConditions,  # noqa: F401  (re-exported for callers of this module)
    _aero,
    _assemble,
    _assemble_paired,
    _assemble_paired_dq,
    _positive_scalar,
    _structural,
)

__all__ = [
    "BranchInfo",
    "Crossing",
    "FlutterResult",
    "FlutterSweepResult",
    "RootLocus",
    "find_crossings",
    "flutter_search",
    "flutter_sweep",
    "root_locus",
]

#: Prediction ratio (distance of the assigned root from its prediction over the
#: distance of the best competitor) above which a step is split.
_AMBIGUOUS = 0.5
#: Stricter ratio for steps across which a real part changes sign (the bracket's branch).
_AMBIGUOUS_SIGN = 0.3
#: Root displacement over local root spacing above which a step may hide a veering ...
_STEP = 0.5
#: ... unless the prediction is this much closer than any competitor (a resolved
#: crossing or a smooth close pass), the only case where such a step is kept.
_CLOSE = 0.01
#: Roots closer than this times the largest root magnitude coincide (are interchangeable).
_COINCIDENT = 1e-9
#: Default initial grid of the single-case search (steps are refined where needed).
_N_POINTS = 25
#: Default grid of the batched sweep; eigenvalue cost per variation scales with it.
_N_POINTS_SWEEP = 12
#: Splitting depth limit for unclear steps of the batched sweep.
_SWEEP_DEPTH = 3


# ---------------------------------------------------------------------------
# result records
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class BranchInfo:
    """Identity of one root-locus branch, taken at the reference point ``q = 0``.

    Attributes
    ----------
    index : int
        Column of the branch in :class:`RootLocus` arrays.
    kind : {"structural", "lag", "actuator", "controller"}
        Structural root (from ``GM, GB, GK``), aerodynamic lag root, or (closed
        loop, :mod:`app.numerics.control`) an actuator or compensator pole.
    mode : int or None
        1-based structural mode number (ascending undamped natural frequency
        of ``GK, GM``); None for lag branches.
    lag : int or None
        0-based index into ``R`` for lag branches; None otherwise.
    root0 : complex
        Root at the reference point.
    omega0 : float
        Undamped natural frequency of the mode (rad/s) for structural
        branches; ``|root0|`` for lag branches.
    upper : bool
        True for the upper member of a structural pair (``Im >= 0``, or the
        larger of two real roots).
    """

    index: int
    kind: str
    mode: int | None
    lag: int | None
    root0: complex
    omega0: float
    upper: bool


@dataclass(frozen=True)
class RootLocus:
    """Tracked roots of Eq. 14 along a dynamic-pressure sweep.

    Attributes
    ----------
    q, V : ndarray, shape (n_q,)
        Dynamic pressures (ascending) and airspeeds of the tracked points,
        including the points inserted by step refinement.
    roots : ndarray, complex, shape (n_q, N)
        ``roots[i, j]`` is branch ``j`` at ``q[i]``.
    branches : tuple of BranchInfo
        Identity of each column.
    b : float
        Semichord (for reduced frequencies).
    rho : float or None
        Density for matched conditions.
    unresolved_steps : int
        Steps whose assignment stayed ambiguous at the refinement limit
        (0 for a clean locus).
    """

    q: np.ndarray
    V: np.ndarray
    roots: np.ndarray
    branches: tuple[BranchInfo, ...]
    b: float
    rho: float | None = None
    unresolved_steps: int = 0

    @property
    def re(self) -> np.ndarray:
        """Real parts (1/s), shape (n_q, N)."""
        return self.roots.real

    @property
    def im(self) -> np.ndarray:
        """Imaginary parts (rad/s), shape (n_q, N)."""
        return self.roots.imag

    @property
    def freq(self) -> np.ndarray:
        """Frequencies ``|Im|`` (rad/s), shape (n_q, N)."""
        return np.abs(self.roots.imag)

    @property
    def freq_hz(self) -> np.ndarray:
        """Frequencies ``|Im| / 2 pi`` (Hz), shape (n_q, N)."""
        return self.freq / (2.0 * np.pi)

    @property
    def damping(self) -> np.ndarray:
        """Damping ratios ``zeta = -Re / |lambda|`` (0 where ``lambda = 0``)."""
        mag = np.abs(self.roots)
        with np.errstate(invalid="ignore", divide="ignore"):
            z = -self.roots.real / mag
        return np.where(mag > 0.0, z, 0.0)

    @property
    def k(self) -> np.ndarray:
        """Reduced frequencies ``|Im| b / V`` (inf where ``V = 0``)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.freq * self.b / self.V[:, None]

    def structural(self, upper_only: bool = True) -> list[int]:
        """Column indices of the structural branches, by mode number."""
        out = [br for br in self.branches if br.kind == "structural" and (br.upper or not upper_only)]
        return [br.index for br in sorted(out, key=lambda br: (br.mode, not br.upper))]

    def lags(self) -> list[int]:
        """Column indices of the aerodynamic lag branches."""
        return [br.index for br in self.branches if br.kind == "lag"]

    def mode(self, number: int) -> np.ndarray:
        """Roots of the upper branch of structural mode ``number`` (1-based), shape (n_q,)."""
        for br in self.branches:
            if br.kind == "structural" and br.mode == number and br.upper:
                return self.roots[:, br.index]
        raise ValueError(f"number: no structural mode {number} in this locus")


@dataclass(frozen=True)
class Crossing:
    """One crossing of the imaginary axis by a root-locus branch.

    Shared by the state-space search (this module) and the p-k method.

    Attributes
    ----------
    kind : {"flutter", "divergence"}
        Complex pair through ``s = +/- i omega`` or real root through 0.
    direction : {"destabilizing", "stabilizing"}
        Left-to-right (instability onset) or right-to-left with increasing q.
    q, V : float
        Dynamic pressure and airspeed at the crossing (``q_F, V_F``).
    rho : float or None
        Density (matched conditions) or None.
    omega : float
        Crossing frequency ``omega_F`` (rad/s), 0 for divergence.
    freq_hz : float
        ``omega_F / 2 pi``.
    k : float
        Reduced frequency ``omega_F b / V_F``.
    eigenvalue : complex
        Root at the crossing.
    slope : float
        ``d Re(lambda) / dq`` at the crossing.
    mode : int or None
        Structural mode number of the branch (its ``q = 0`` identity), None
        for a lag branch.
    branch_kind : str
        "structural" or "lag".
    branch_omega0 : float
        ``q = 0`` natural frequency of the branch (rad/s).
    participation : ndarray, shape (n,)
        ``|xi_i| / max |xi|`` of the crossing eigenvector (modal participation).
    valid : bool
        False when ``k`` lies outside the tabulated aerodynamic data (the root
        is then an artefact of the approximation, not flutter).
    method : str
        "state-space" or "p-k".
    q_rtol : float
        Relative tolerance ``|dq| / q`` to which ``q`` was located.
    """

    kind: str
    direction: str
    q: float
    V: float
    rho: float | None
    omega: float
    freq_hz: float
    k: float
    eigenvalue: complex
    slope: float
    mode: int | None
    branch_kind: str
    branch_omega0: float
    participation: np.ndarray
    valid: bool = True
    method: str = "state-space"
    q_rtol: float = 1e-6


@dataclass(frozen=True)
class FlutterResult:
    """Outcome of a stability search.

    Attributes
    ----------
    crossings : tuple of Crossing
        Every valid crossing in the searched range, ordered by ``q``.
    spurious : tuple of Crossing
        Crossings at reduced frequencies outside the aerodynamic data,
        ordered by ``q`` (not flutter).
    root_locus : RootLocus or None
        The tracked locus the crossings were found on (None for p-k).
    """

    crossings: tuple[Crossing, ...]
    spurious: tuple[Crossing, ...] = ()
    root_locus: RootLocus | None = None

    @property
    def flutter(self) -> Crossing | None:
        """Lowest-q destabilizing flutter crossing, or None."""
        return next((c for c in self.crossings if c.kind == "flutter" and c.direction == "destabilizing"), None)

    @property
    def divergence(self) -> Crossing | None:
        """Lowest-q destabilizing divergence crossing, or None."""
        return next((c for c in self.crossings if c.kind == "divergence" and c.direction == "destabilizing"), None)

    @property
    def first_instability(self) -> Crossing | None:
        """Lowest-q destabilizing crossing of any kind, or None."""
        return next((c for c in self.crossings if c.direction == "destabilizing"), None)


# ---------------------------------------------------------------------------
# sweep definition
# ---------------------------------------------------------------------------
def _flight_coeffs(rho, b, q, V):
    """``c1 = q b / V, c2 = q b^2 / V^2, vb = V / b`` of Eq. 14 along the sweep.

    Matched flight (``rho`` given) writes them as ``c1 = rho V b / 2, c2 =
    rho b^2 / 2``, finite at ``V = 0``.
    """
    if rho is not None:
        return 0.5 * rho * V * b, np.full(np.shape(q), 0.5 * rho * b * b), V / b
    return q * b / V, q * b * b / V**2, V / b


def _dcoeffs(rho, b, V):
    """``d(c1, c2, V/b)/dq`` along the sweep, ``c1 = q b / V``, ``c2 = q b^2 / V^2`` (Eq. 14)."""
    V = np.asarray(V, dtype=float)
    with np.errstate(divide="ignore"):
        if rho is not None:
            # Matched: V = sqrt(2 q / rho), c1 = rho V b / 2, c2 = rho b^2 / 2.
            return b / (2.0 * V), np.zeros(V.shape), 1.0 / (rho * V * b)
    return np.full(V.shape, b) / V, np.full(V.shape, b * b) / V**2, np.zeros(V.shape)


class _FlightPath:
    """The flight-condition law of a sweep: fixed ``V_fixed`` (non-matched) or fixed ``rho`` (matched)."""

    V_fixed: float | None
    rho: float | None

    def V(self, q):
        q = np.asarray(q, dtype=float)
        if self.rho is not None:
            return np.sqrt(2.0 * np.maximum(q, 0.0) / self.rho)
        return np.full(q.shape, self.V_fixed)

    def t(self, q):
        """Grid variable of the branch predictions: ``V`` when matched, ``q`` otherwise."""
        return self.V(q) if self.rho is not None else np.asarray(q, dtype=float)


@dataclass
class _Sweep(_FlightPath):
    """Flight-condition law ``V(q)`` and the Eq. 14 stack for one system."""

    system: AeroelasticSystem
    V_fixed: float | None
    rho: float | None
    n_eig: int = field(default=0)
    method: ClassVar[str] = "state-space"

    @property
    def N(self) -> int:
        """Number of states of the tracked matrix."""
        return self.system.n_states

    def identify(self, q_ref: float, w: np.ndarray):
        """Branch names of the roots ``w`` at ``q_ref``: ``infos, order`` and the matched ``V = 0`` origin or None.

        ``order[j]`` is the column of ``w`` that starts branch ``j``; the
        origin (matched flight only) is in the column order of ``w``.
        """
        infos, order, is_lag = _identify(self, q_ref, w)
        origin = None
        if self.rho is not None:
            sys_ = self.system
            origin = np.zeros(w.size, complex)
            origin[~is_lag] = _origin_roots(sys_.GM, sys_.GB, sys_.GK, sys_.A2[:, :sys_.n], self.rho, sys_.b,
                                            w[~is_lag])
        return infos, order, origin

    def matrices(self, q) -> np.ndarray:
        q = np.atleast_1d(np.asarray(q, dtype=float))
        return self.system._stack(q, self.V(q), self.rho)

    def eigvals(self, q):
        A = self.matrices(q)
        self.n_eig += A.shape[0]
        return np.linalg.eigvals(A)

    def paired(self, idx, q):
        """Eq. 14 at ``q`` for crossing refinement (one structural case: ``idx`` unused)."""
        return self.matrices(q)

    def paired_d(self, idx, q):
        """Eq. 14 at ``q`` and its ``q``-derivative along the sweep (``idx`` unused)."""
        sys_ = self.system
        n = sys_.n
        q = np.atleast_1d(np.asarray(q, dtype=float))
        V = self.V(q)
        b = sys_.b
        shp = (q.size, n, n)
        return _assemble_paired_dq(
            np.broadcast_to(sys_.GM, shp), np.broadcast_to(sys_.GB, shp), np.broadcast_to(sys_.GK, shp),
            sys_.A0[:, :n], sys_.A1[:, :n], sys_.A2[:, :n], sys_.D, sys_.E[:, :n], sys_.R,
            q, *_flight_coeffs(self.rho, b, q, V), *_dcoeffs(self.rho, b, V),
        )


def _sweep_from_args(system, condition, V, rho) -> _Sweep:
    if not isinstance(system, AeroelasticSystem):
        raise ValueError("system: must be an AeroelasticSystem")
    if condition == "nonmatched":
        if V is None:
            raise ValueError("V: the airspeed is required for condition='nonmatched'")
        Vf = float(V)
        if not np.isfinite(Vf) or Vf <= 0.0:
            raise ValueError(f"V: must be positive and finite, got {V}")
        return _Sweep(system, Vf, None)
    if condition == "matched":
        if rho is None:
            raise ValueError("rho: the density is required for condition='matched'")
        r = float(rho)
        if not np.isfinite(r) or r <= 0.0:
            raise ValueError(f"rho: must be positive and finite, got {rho}")
        return _Sweep(system, None, r)
    raise ValueError(f"condition: must be 'nonmatched' or 'matched', got {condition!r}")


def _q_bounds(sweep: _Sweep, q_range, V_range) -> tuple[float, float]:
    if (q_range is None) == (V_range is None):
        raise ValueError("q_range, V_range: give exactly one of them")
    if V_range is not None:
        if sweep.rho is None:
            raise ValueError("V_range: only meaningful for condition='matched'; give q_range")
        lo, hi = _pair(V_range, "V_range")
        return 0.5 * sweep.rho * lo * lo, 0.5 * sweep.rho * hi * hi
    return _pair(q_range, "q_range")


def _pair(r, name) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in r)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a (low, high) pair of numbers") from exc
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo < 0.0 or hi <= lo:
        raise ValueError(f"{name}: need 0 <= low < high (finite), got {r}")
    return lo, hi


# ---------------------------------------------------------------------------
# matching
# ---------------------------------------------------------------------------
def _row_scale(w: np.ndarray) -> np.ndarray:
    """Per-root distance scale: the root's own magnitude, floored near s = 0."""
    mag = np.abs(w)
    floor = max(1e-2 * float(np.median(mag)), 1e-12 * float(mag.max(initial=0.0)), 1e-300)
    return np.maximum(mag, floor)


def _re_floor(w: np.ndarray) -> float:
    """Real parts below this are numerically zero (e.g. rigid-body roots at q = 0)."""
    return 1e-9 * max(float(np.abs(w).max(initial=0.0)), 1e-300)


def _sign(re: np.ndarray, floor) -> np.ndarray:
    return np.where(re > floor, 1, np.where(re < -floor, -1, 0))


def _coincident(w: np.ndarray) -> np.ndarray:
    """``C[..., i, j]``: roots ``i`` and ``j`` of ``w`` coincide to round-off (``i == j`` included).

    Repeated roots are common and exact in theory: identical actuators fed
    by one command keep their poles in the uncontrollable difference
    modes, Roger's lag roots repeat once per mode.  Such roots are
    interchangeable, so no assignment among them is ambiguous.
    """
    tol = _COINCIDENT * np.maximum(np.abs(w).max(axis=-1), 1e-300)
    return np.abs(w[..., :, None] - w[..., None, :]) <= tol[..., None, None]


def _separation(w: np.ndarray) -> np.ndarray:
    """Distance from each root to the nearest other root of the same set that it does not coincide with."""
    return _spacing(w)[0]


def _spacing(w: np.ndarray):
    """:func:`_separation` and, per set, whether two of its roots coincide (a repeated root)."""
    d = np.abs(w[..., :, None] - w[..., None, :])
    tol = _COINCIDENT * np.maximum(np.abs(w).max(axis=-1), 1e-300)
    same = d <= tol[..., None, None]
    d[same] = np.inf
    repeated = same.sum(axis=(-1, -2)) > w.shape[-1]
    return (d.min(axis=-1) if w.shape[-1] > 1 else np.full(w.shape, np.inf)), repeated


def _extrapolate(T: np.ndarray, Y: np.ndarray, n_hist: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Predict each branch at ``t`` from up to three tracked points (Lagrange, in the grid variable).

    ``T`` (E, 3) and ``Y`` (E, 3, N) hold the history oldest first; only the
    last ``n_hist[e]`` entries of row ``e`` are meaningful.  One point gives a
    constant, two a linear, three a quadratic prediction.
    """
    t0, t1, t2 = T[:, 0], T[:, 1], T[:, 2]
    y0, y1, y2 = Y[:, 0], Y[:, 1], Y[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        lin = y2 + (y2 - y1) * ((t - t2) / (t2 - t1))[:, None]
        L0 = (t - t1) * (t - t2) / ((t0 - t1) * (t0 - t2))
        L1 = (t - t0) * (t - t2) / ((t1 - t0) * (t1 - t2))
        L2 = (t - t0) * (t - t1) / ((t2 - t0) * (t2 - t1))
        quad = L0[:, None] * y0 + L1[:, None] * y1 + L2[:, None] * y2
    # Two history points much closer together than the step ahead make the
    # quadratic ill-conditioned (e.g. the virtual V = 0 point next to q_ref).
    quad_ok = (n_hist >= 3) & (t1 - t0 >= 0.25 * np.abs(t - t2))
    out = np.where(quad_ok[:, None], quad, np.where((n_hist >= 2)[:, None], lin, y2))
    return np.where(np.isfinite(out), out, y2)


def _step_match(wa, wb, pred, sep_a, sep_b, rep_a, rep_b):
    """Nearest-neighbour assignment of the roots ``wa`` to ``wb`` from their predictions, shape (E, N).

    Returns ``p`` (root ``r`` of ``wa`` is root ``p[r]`` of ``wb``) and per
    row: ``ratio``, the largest distance-to-prediction of an assigned root over
    the distance to its best competitor (row or column); ``step``, the largest
    root displacement over the distance to the nearest other root at either
    end (a step of the order of the local root spacing may hide a veering);
    ``sign``, True where a matched real part changes sign; ``perm``, False
    where the nearest neighbours do not form a permutation.  Moving real
    roots are matched in their order along the axis (and trusted) where both
    ends have equally many and no complex root is matched to a real one.
    ``sep_a, rep_a`` and ``sep_b, rep_b`` are :func:`_spacing` of ``wa`` and
    ``wb`` (root spacing, and which rows hold repeated roots).
    """
    E, N = wa.shape
    ee = np.arange(E)[:, None]
    rr = np.arange(N)[None, :]
    tol = _COINCIDENT * np.maximum(np.maximum(np.abs(wa).max(axis=1), np.abs(wb).max(axis=1)), 1e-300)
    D = np.abs(pred[:, :, None] - wb[:, None, :])
    p = D.argmin(axis=2)
    best = D[ee, rr, p]
    Dx = D.copy()
    Dx[ee, rr, p] = np.inf
    alt_row, alt_arg = Dx.min(axis=2), Dx.argmin(axis=2)
    alt_col = np.take_along_axis(Dx.min(axis=1), p, axis=1)
    still_r = np.zeros((E, N), bool)
    still_c = still_r.copy()
    # Repeated roots at either end, or a root that has not moved (a stationary one).
    unmoved = np.abs(np.take_along_axis(wb, p, axis=1) - wa) <= tol[:, None]
    close = np.flatnonzero(rep_a | rep_b | unmoved.any(axis=1))
    if close.size:
        # Repeated or stationary roots (see _match_repeated).
        pred, sep_a, sep_b = pred.copy(), sep_a.copy(), sep_b.copy()
        out = _match_repeated(wa[close], wb[close], pred[close], D[close], tol[close])
        p[close], pred[close], still_r[close], still_c[close] = out[:4]
        best[close], alt_row[close], alt_col[close], alt_arg[close] = out[4:8]
        sep_a[close], sep_b[close] = out[8:]
    moving = ~still_r
    alt = np.minimum(alt_row, alt_col)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(alt > 0.0, best / alt, np.where(best > 0.0, np.inf, 0.0))
    # Real roots cannot pass each other without colliding, and a collision's pair returns
    # to the axis in the same order (the upper member is the larger real root).  So where
    # the moving real roots at both ends are equally many and no complex root is matched
    # to a real one (no pair left or reached the axis), the real roots are matched in
    # their order along the axis, for certain.
    real_a = moving & (np.abs(wa.imag) <= tol[:, None])
    real_b = ~still_c & (np.abs(wb.imag) <= tol[:, None])
    n_real = real_a.sum(axis=1)
    to_real = np.take_along_axis(real_b, p, axis=1)
    ordered = (n_real == real_b.sum(axis=1)) & ~np.any(~real_a & moving & to_real, axis=1) & (n_real > 0)
    e = np.flatnonzero(ordered)
    if e.size:
        ka = np.argsort(np.where(real_a[e], wa[e].real, np.inf), axis=1, kind="stable")
        kb = np.argsort(np.where(real_b[e], wb[e].real, np.inf), axis=1, kind="stable")
        rank = np.argsort(ka, axis=1)  # position of each root of wa along the axis
        by_order = np.take_along_axis(kb, rank, axis=1)
        p[e] = np.where(real_a[e], by_order, p[e])
    perm = np.all(np.sort(p, axis=1) == rr, axis=1)
    wbp = np.take_along_axis(wb, p, axis=1)
    sure = still_r | (ordered[:, None] & real_a)
    r = np.where(sure, 0.0, r)
    ratio = r.max(axis=1, initial=0.0)
    mv = np.abs(wbp - wa)
    # A root growing by the predicted factor (lag roots from a tiny q_ref grow like V) keeps its
    # spacing in proportion.
    mag_a = np.abs(wa)
    grow = np.divide(np.abs(pred), mag_a, out=np.ones(wa.shape), where=mag_a > 0.0)
    sep = np.minimum(sep_a * np.maximum(grow, 1.0), np.take_along_axis(sep_b, p, axis=1))
    mag = np.abs(wa).max(axis=1, initial=0.0)
    still = mv <= 1e-12 * np.maximum(mag, 1e-300)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        st = np.where(still | sure, 0.0, mv / sep)
    # A root moving by more than its spacing is trusted only if its own prediction is sharp.
    step = np.where(r > _CLOSE, st, 0.0).max(axis=1, initial=0.0)
    fl = 1e-9 * np.maximum(mag, 1e-300)[:, None]
    sign = np.any(_sign(wa.real, fl) != _sign(wbp.real, fl), axis=1)
    # Per-root detail for the pair resolution: row ratio, displacement ratio, second-best root.
    with np.errstate(divide="ignore", invalid="ignore"):
        r_row = np.where(sure, 0.0, np.where(alt_row > 0.0, best / alt_row, np.inf))
    return p, ratio, step, sign, perm, (r_row, st, alt_arg)


def _match_repeated(wa, wb, pred, D, tol):
    """Nearest-neighbour matching of :func:`_step_match` for rows with repeated or stationary roots.

    Stationary roots sit at the same place at both ends (to round-off):
    ``q``-independent, e.g. the uncontrollable modes of identical actuators.
    They keep their place and are nobody's competitor, so a moving root may
    pass them within a step.  Branches predicted at one repeated root are
    interchangeable: they take its coincident roots in turn, and roots taken
    by such fellow branches are no competitors either.  Returns ``p``, the
    predictions (stationary rows: their own root), the stationary masks of
    rows and columns, per root the distance to its choice, to the best
    competing root and branch, the competing root's column, and the root
    spacings at both ends without the coincident and stationary roots.
    """
    E, N = wa.shape
    ee = np.arange(E)[:, None]
    rr = np.arange(N)[None, :]
    t3 = tol[:, None, None]
    Dab = np.abs(wa[:, :, None] - wb[:, None, :])
    S = Dab <= t3
    still_r, still_c = S.any(axis=2), S.any(axis=1)
    pred = np.where(still_r, wa, pred)
    D = np.where(still_r[:, :, None], Dab, D)
    p = np.where(still_r[:, :, None] == still_c[:, None, :], D, np.inf).argmin(axis=2)
    dA = np.abs(wa[:, :, None] - wa[:, None, :])
    dB = np.abs(wb[:, :, None] - wb[:, None, :])
    Cb = dB <= t3
    Cp = np.abs(pred[:, :, None] - pred[:, None, :]) <= t3
    multi = Cp.sum(axis=2) > 1
    if multi.any():
        M = Cb[ee, p]
        rank = np.tril(Cp, k=-1).sum(axis=2)
        cs = np.cumsum(M, axis=2)
        pick = (cs > rank[..., None]).argmax(axis=2)  # the rank-th coinciding column
        p = np.where(multi & (rank < cs[..., -1]), pick, p)
        # Where the repeated root splits, the optimal assignment (the branches are interchangeable).
        for e in np.flatnonzero(~np.all(np.sort(p, axis=1) == rr, axis=1) & multi.any(axis=1)):
            p[e] = _assign(wb[e], pred[e])
    lab = Cp.argmax(axis=2)
    owner = np.argsort(p, axis=1)
    moving = ~still_r
    M = Cb[ee, p] | (np.take_along_axis(lab, owner, axis=1)[:, None, :] == lab[:, :, None])
    M |= moving[:, :, None] & still_c[:, None, :]
    best = D[ee, rr, p]
    Dm = np.where(M, np.inf, D)
    Dcol = np.swapaxes(D, 1, 2)[ee, p]  # distance of branch r' to branch r's choice
    alt_col = np.where(Cp | (moving[:, :, None] & still_r[:, None, :]), np.inf, Dcol).min(axis=2)
    # The spacing a moving root sees leaves coincident and stationary roots out.
    dA[(dA <= t3) | still_r[:, None, :]] = np.inf
    dB[Cb | still_c[:, None, :]] = np.inf
    return p, pred, still_r, still_c, best, Dm.min(axis=2), alt_col, Dm.argmin(axis=2), dA.min(axis=2), dB.min(axis=2)


def _lagrange_rows(Tn: np.ndarray, Yn: np.ndarray, tt: np.ndarray) -> np.ndarray:
    """Row-wise Lagrange interpolation: nodes ``Tn`` (E, K), values ``Yn`` (E, K), samples ``tt`` (E, S)."""
    K = Tn.shape[1]
    out = np.zeros(tt.shape, complex)
    for k in range(K):
        L = np.ones(tt.shape)
        for m in range(K):
            if m != k:
                L = L * ((tt - Tn[:, m, None]) / (Tn[:, k] - Tn[:, m])[:, None])
        out = out + L * Yn[:, k, None]
    return out


def _resolve_pairs(Y, T, nh, wb, tb, p, r_row, st, alt_col):
    """Assign close pairs of roots across a step from their symmetric functions, without new eigenvalues.

    Near a close approach (a branch point of ``lambda(q)`` just off the real
    axis: a coalescence, a veering) single-branch predictions fail, but the
    pair's mean ``m`` and squared half-difference ``d`` are analytic there.
    Row ``e`` holds one step: history ``Y[e]`` (3, N) in the order of the
    roots ``wa = Y[e, 2]``, its grid variable ``T[e]`` with ``nh[e]`` valid
    points, the roots ``wb[e]`` at ``tb[e]`` and the nearest-neighbour
    assignment ``p[e]`` with the per-root detail of :func:`_step_match`.
    The competing pairs of a row are taken in turn (worst ratio first, all
    rows at once): ``m, d`` are extrapolated to ``tb``; the two roots there
    nearest ``m +/- sqrt(d)`` must reproduce them far better than the
    distance to any other root; ``d`` is interpolated through the history
    points and ``tb`` and the half-difference is continued as the square
    root of that polynomial across the step.  The continuation is accepted
    only where the polynomial stays away from zero by more than its
    interpolation error (estimated by the interpolant of one degree less),
    so the side on which the path passes the branch point is certain.  A
    conjugate pair meeting or leaving the real axis (or a double real root,
    e.g. a rigid-body mode at ``q = 0``) shares one identity; the
    :attr:`BranchInfo.upper` convention (upper member <-> larger real root)
    assigns it.  Returns the new assignments (E, N) and per row True where
    every competing pair was resolved.
    """
    E, N = wb.shape
    cols = np.arange(N)
    same = p[:, :, None] == p[:, None, :]
    shared = same.sum(axis=2) > 1
    bad = shared | (r_row > _AMBIGUOUS_SIGN) | ((r_row > _CLOSE) & (st > _STEP))
    ok = bad.any(axis=1)
    newp = p.copy()
    used_r = np.zeros((E, N), bool)
    used_c = np.zeros((E, N), bool)
    order = np.argsort(np.where(bad, -r_row, np.inf), axis=1, kind="stable")
    n_bad = bad.sum(axis=1)
    tol = 1e-10 * np.maximum(np.abs(wb).max(axis=1), 1e-300)
    for k in range(int(n_bad.max(initial=0))):
        A = np.flatnonzero(ok & (n_bad > k))
        r = order[A, k]
        A, r = A[~used_r[A, r]], r[~used_r[A, r]]
        if A.size == 0:
            continue
        tgt = np.where(shared[A, r], p[A, r], alt_col[A, r])
        eq = p[A] == tgt[:, None]
        eq[np.arange(A.size), r] = False
        good = eq.sum(axis=1) == 1
        r2 = eq.argmax(axis=1)
        good &= ~used_r[A, r2]
        u, v = Y[A, :, r], Y[A, :, r2]
        mh = np.stack([0.5 * (u + v), (0.5 * (u - v)) ** 2], axis=2)
        m_p, d_p = _extrapolate(T[A], mh, nh[A], tb[A]).T
        z = np.sqrt(d_p)
        w = wb[A]
        c1 = np.abs(w - (m_p + z)[:, None]).argmin(axis=1)
        dz = np.abs(w - (m_p - z)[:, None])
        dz[np.arange(A.size), c1] = np.inf
        c2 = dz.argmin(axis=1)
        good &= ~used_c[A, c1] & ~used_c[A, c2]
        ia = np.arange(A.size)
        w1, w2 = w[ia, c1], w[ia, c2]
        m_b, d_b = 0.5 * (w1 + w2), (0.5 * (w1 - w2)) ** 2
        dist = np.minimum(np.abs(w - w1[:, None]), np.abs(w - w2[:, None]))
        dist[ia, c1] = np.inf
        dist[ia, c2] = np.inf
        iso = dist.min(axis=1) if N > 2 else np.full(A.size, np.inf)
        good &= np.abs(m_p - m_b) + np.sqrt(np.abs(d_p - d_b)) < 0.3 * iso
        ua, va = u[:, 2], v[:, 2]

        def closed(x, y, tl):
            return (np.abs(x - np.conj(y)) <= tl) | ((x.imag == 0.0) & (y.imag == 0.0))

        cl = closed(ua, va, tol[A]) & closed(w1, w2, tol[A])
        # One conjugate pair (or two real roots of one): shared identity, the upper convention.
        hi_a = (ua.imag > va.imag) | ((ua.imag == va.imag) & (ua.real >= va.real))
        hi_b = (w1.imag > w2.imag) | ((w1.imag == w2.imag) & (w1.real >= w2.real))
        keep1 = np.where(cl, hi_a == hi_b, False)
        cont = good & ~cl
        good &= cl | (nh[A] >= 2)
        for K in (2, 3):
            g = np.flatnonzero(cont & (nh[A] == K))
            if g.size == 0:
                continue
            Tp = np.concatenate([T[A[g], 3 - K:], tb[A[g], None]], axis=1)
            dp = np.concatenate([mh[g, 3 - K:, 1], d_b[g, None]], axis=1)
            tt = np.linspace(Tp[:, -2], Tp[:, -1], 33, axis=1)
            dd = _lagrange_rows(Tp, dp, tt)
            # Interpolation error estimate: the interpolant of one degree less.
            err = np.abs(dd - _lagrange_rows(Tp[:, 1:], dp[:, 1:], tt)).max(axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                # The samples must resolve the phase of d (no jump of the square root's sign);
                # the continuous square root then turns by half the accumulated phase.
                dph = np.angle(dd[:, 1:] / dd[:, :-1])
                fine = (err < 0.25 * np.abs(dd).min(axis=1)) & (np.abs(dph).max(axis=1) <= 1.0)
                sq = (0.5 * (ua[g] - va[g]) * np.sqrt(np.abs(dd[:, -1]) / np.abs(dd[:, 0]))
                      * np.exp(0.5j * dph.sum(axis=1)))
            good[g] &= fine
            keep1[g] = np.abs((w1[g] - m_b[g]) - sq) <= np.abs((w2[g] - m_b[g]) - sq)
        good &= cl | (nh[A] >= 2)
        Ag, rg, r2g = A[good], r[good], r2[good]
        a1 = np.where(keep1[good], c1[good], c2[good])
        a2 = np.where(keep1[good], c2[good], c1[good])
        newp[Ag, rg], newp[Ag, r2g] = a1, a2
        used_r[Ag, rg] = used_r[Ag, r2g] = True
        used_c[Ag, c1[good]] = used_c[Ag, c2[good]] = True
        ok[A[~good]] = False
    ok &= np.all(np.sort(newp, axis=1) == cols[None, :], axis=1)
    return np.where(ok[:, None], newp, p), ok


def _unclear(ratio, step, sign, perm):
    """Steps whose assignment is not trusted: they are split (eigenvalues at the midpoint)."""
    thr = np.where(sign, _AMBIGUOUS_SIGN, _AMBIGUOUS)
    return ~perm | (ratio > thr) | (step > _STEP)


def _assign(wb, pred):
    """Optimal assignment on the prediction distance (steps left unclear at the refinement limit)."""
    C = np.abs(pred[:, None] - wb[None, :])
    r, c = linear_sum_assignment(C)
    p = np.empty(pred.size, dtype=int)
    p[r] = c
    return p


# ---------------------------------------------------------------------------
# branch identity at the reference point
# ---------------------------------------------------------------------------
def _undamped_modes(GM, GK):
    """Undamped modes ``(omega, chi)`` of ``GK, GM`` (Eq. 23), ascending, ``chi^T GM chi = I``."""
    if np.allclose(GM, GM.T) and np.allclose(GK, GK.T):
        lam, chi = scipy.linalg.eigh(GK, GM)
    else:
        lam, chi = scipy.linalg.eig(GK, GM)
        order = np.argsort(lam.real)
        lam, chi = lam.real[order], chi[:, order].real
        chi = chi / np.sqrt(np.einsum("ij,ik,kj->j", chi, GM, chi))
    return np.sqrt(np.maximum(lam, 0.0)), chi


def _identify(sweep: "_Sweep", q_ref: float, w) -> tuple[list[BranchInfo], np.ndarray, np.ndarray]:
    """Name the roots ``w`` of Eq. 14 at ``q_ref``.

    At ``q_ref`` (0, or a tiny ``q`` when matched) Eq. 14 decouples into the
    structural roots of Eq. 18 and the lag roots ``(V/b) R``, so the
    structural eigenvectors come from the ``2n`` problem; they are correlated
    with the undamped modes of Eq. 23 to number the branches.  Returns the
    infos, the column order (branch -> root of ``w``) and a mask of the roots
    of ``w`` that are lag roots.
    """
    sys_ = sweep.system
    n, b = sys_.n, sys_.b
    V_ref = float(sweep.V(q_ref))
    c1, c2, _ = _flight_coeffs(sweep.rho, b, q_ref, V_ref)
    Mr = sys_.GM + c2 * sys_.A2[:, :n]
    Z = np.zeros((2 * n, 2 * n))
    Z[:n, n:] = np.eye(n)
    Z[n:, :n] = -np.linalg.solve(Mr, sys_.GK + q_ref * sys_.A0[:, :n])
    Z[n:, n:] = -np.linalg.solve(Mr, sys_.GB + c1 * sys_.A1[:, :n])
    s_struct, v_struct = np.linalg.eig(Z)
    expected = np.concatenate([s_struct, (V_ref / b) * sys_.R])
    C = np.abs(w[:, None] - expected[None, :]) / _row_scale(expected)[None, :]
    rows, cols = linear_sum_assignment(C)
    exp_of = np.empty(w.size, dtype=int)
    exp_of[rows] = cols
    is_lag = exp_of >= 2 * n
    struct_idx = np.flatnonzero(~is_lag)
    omega, chi = _undamped_modes(sys_.GM, sys_.GK)
    xi = v_struct[:n, exp_of[struct_idx]]
    num = np.abs(chi.T @ sys_.GM @ xi) ** 2
    den = np.real(np.einsum("ij,ik,kj->j", xi.conj(), sys_.GM, xi))
    corr = num / np.maximum(den, 1e-300)[None, :]
    # Each mode owns two structural roots: duplicate the mode rows.
    srow, scol = linear_sum_assignment(1.0 - np.vstack([corr, corr]))
    mode_of = {int(struct_idx[c]): int(r % n) for r, c in zip(srow, scol)}
    infos: list[BranchInfo] = []
    order: list[int] = []
    for j in range(n):
        roots_j = [r for r, mj in mode_of.items() if mj == j]
        roots_j.sort(key=lambda r: (w[r].imag, w[r].real), reverse=True)
        for pos, r in enumerate(roots_j):
            infos.append(BranchInfo(len(order), "structural", j + 1, None, complex(w[r]), float(omega[j]), pos == 0))
            order.append(r)
    lag_roots = sorted(np.flatnonzero(is_lag), key=lambda r: exp_of[r])
    for r in lag_roots:
        infos.append(BranchInfo(len(order), "lag", None, int(exp_of[r] - 2 * n), complex(w[r]), float(abs(w[r])),
                                False))
        order.append(int(r))
    return infos, np.asarray(order, dtype=int), is_lag


# ---------------------------------------------------------------------------
# tracking
# ---------------------------------------------------------------------------
class _Track:
    """Points and step assignments of one tracked sweep (single structural case).

    Steps are matched from predictions (quadratic extrapolation of each
    branch over the previous points), all steps of a pass at once; a step
    whose assignment is unclear is split, all such steps of a level at once
    (one stacked eigenvalue call).  With ``origin`` (matched conditions) a
    virtual first point at ``q = V = 0`` carries the lag roots at 0, so
    the first step predicts them proportional to ``V``.
    """

    def __init__(self, sweep, q, W, origin=None):
        self.sweep = sweep
        self.k0 = 0 if origin is None else 1
        if origin is not None:
            q = np.concatenate([[0.0], q])
            W = np.concatenate([origin[None], W])
        self.q = q
        self.t = sweep.t(q)
        self.W = W
        self.sep, self.rep = _spacing(W)
        ns, N = W.shape[0] - 1, W.shape[1]
        self.P = np.tile(np.arange(N), (ns, 1))
        self.Pinv = self.P.copy()
        self.pred = W[:-1].copy()
        self.ratio = np.zeros(ns)
        self.step = np.zeros(ns)
        self.sign = np.zeros(ns, bool)
        self.perm = np.zeros(ns, bool)
        self.fixed = np.zeros(ns, bool)
        # Nearest neighbours seed the history of the first pass (every step is then computed
        # from predictions; a wrong seed only costs a further pass).
        p0 = np.abs(W[:-1, :, None] - W[1:, None, :]).argmin(axis=2)
        ok = np.all(np.sort(p0, axis=1) == np.arange(N), axis=1)
        self.P[ok], self.Pinv[ok], self.perm[ok] = p0[ok], np.argsort(p0[ok], axis=1), True
        if origin is not None:
            self.P[0], self.Pinv[0] = np.arange(N), np.arange(N)
            self.perm[0] = self.fixed[0] = True

    def _compute(self, i):
        W, P, Pinv = self.W, self.P, self.Pinv
        N = W.shape[1]
        k = i.size
        T = np.zeros((k, 3))
        Y = np.zeros((k, 3, N), complex)
        T[:, 2], Y[:, 2] = self.t[i], W[i]
        nh = np.ones(k, int)
        h1 = (i >= 1) & self.perm[np.maximum(i - 1, 0)]
        idx1 = Pinv[np.maximum(i - 1, 0)]
        T[:, 1] = np.where(h1, self.t[np.maximum(i - 1, 0)], T[:, 2] - 1.0)
        Y[:, 1] = np.take_along_axis(W[np.maximum(i - 1, 0)], idx1, axis=1)
        h2 = h1 & (i >= 2) & self.perm[np.maximum(i - 2, 0)]
        idx2 = np.take_along_axis(Pinv[np.maximum(i - 2, 0)], idx1, axis=1)
        T[:, 0] = np.where(h2, self.t[np.maximum(i - 2, 0)], T[:, 1] - 1.0)
        Y[:, 0] = np.take_along_axis(W[np.maximum(i - 2, 0)], idx2, axis=1)
        nh = 1 + h1 + h2
        pred = _extrapolate(T, Y, nh, self.t[i + 1])
        p, ratio, step, sign, perm, det = _step_match(W[i], W[i + 1], pred, self.sep[i], self.sep[i + 1],
                                                      self.rep[i], self.rep[i + 1])
        # Without history (first pass) only the first step can be settled by pairs.
        e = np.flatnonzero(_unclear(ratio, step, sign, perm) & ((nh >= 2) | (i == 0)))
        if e.size:
            pe, ok = _resolve_pairs(Y[e], T[e], nh[e], W[i[e] + 1], self.t[i[e] + 1], p[e], *(x[e] for x in det))
            e, pe = e[ok], pe[ok]
            p[e], ratio[e], step[e], perm[e] = pe, 0.0, 0.0, True
        changed = np.any(p != P[i], axis=1) | (perm != self.perm[i])
        P[i], self.pred[i] = p, pred
        Pinv[i] = np.argsort(p, axis=1)
        self.ratio[i], self.step[i], self.sign[i], self.perm[i] = ratio, step, sign, perm
        return changed

    def converge(self, todo, max_pass=8):
        ns = self.P.shape[0]
        todo = np.unique(todo)
        todo = todo[(todo >= 0) & (todo < ns)]
        todo = todo[~self.fixed[todo]]
        for _ in range(max_pass):
            if todo.size == 0:
                break
            ch = todo[self._compute(todo)]
            nxt = np.unique(np.concatenate([ch + 1, ch + 2]))
            nxt = nxt[nxt < ns]
            todo = nxt[~self.fixed[nxt]]

    def unclear(self):
        u = _unclear(self.ratio, self.step, self.sign, self.perm) & ~self.fixed
        return u

    def split(self, steps):
        """Insert the midpoints of ``steps``; return the indices of the steps to recompute."""
        qm = 0.5 * (self.q[steps] + self.q[steps + 1])
        Wm = self.sweep.eigvals(qm)
        pos = steps + 1
        self.q = np.insert(self.q, pos, qm)
        self.t = np.insert(self.t, pos, self.sweep.t(qm))
        self.W = np.insert(self.W, pos, Wm, axis=0)
        sep_m, rep_m = _spacing(Wm)
        self.sep = np.insert(self.sep, pos, sep_m, axis=0)
        self.rep = np.insert(self.rep, pos, rep_m, axis=0)
        for name in ("P", "Pinv", "pred", "ratio", "step", "sign", "perm", "fixed"):
            arr = getattr(self, name)
            setattr(self, name, np.insert(arr, pos, arr[steps], axis=0))
        self.perm[steps + np.arange(steps.size)] = False
        self.perm[steps + np.arange(steps.size) + 1] = False
        first = steps + np.arange(steps.size)
        return np.concatenate([first, first + 1, first + 2, first + 3])


def _track(sweep: "_Sweep", q_grid: np.ndarray, W: np.ndarray, max_points: int, origin=None):
    """Match the roots along ``q_grid`` (eigenvalues ``W``), splitting unclear steps.

    Returns ``q, W, P, n_bad`` without the virtual origin: ``P[i]`` maps the
    roots at ``q[i]`` to those at ``q[i + 1]``; ``n_bad`` counts steps still
    unclear at the refinement limit (assigned optimally on the prediction
    distance).
    """
    tr = _Track(sweep, q_grid, W, origin)
    span = float(q_grid[-1] - q_grid[0])
    dq_min = 1e-8 * span
    todo = np.arange(tr.P.shape[0])
    while True:
        tr.converge(todo)
        u = tr.unclear()
        splittable = np.flatnonzero(u & (np.diff(tr.q) > dq_min))
        n_pts = tr.q.size - tr.k0
        if splittable.size == 0 or n_pts + splittable.size > max_points:
            break
        todo = tr.split(splittable)
    bad = np.flatnonzero(tr.unclear())
    for i in bad:
        if not tr.perm[i]:
            tr.P[i] = _assign(tr.W[i + 1], tr.pred[i])
    k0 = tr.k0
    return tr.q[k0:], tr.W[k0:], tr.P[k0:], int(bad.size)


def _origin_roots(GM, GB, GK, A2s, rho, b, w_struct):
    """Structural roots at ``q = V = 0`` (matched flight) in the order of ``w_struct``, shape (..., 2n).

    The virtual first point of a matched sweep: at ``V = 0`` Eq. 14 keeps the
    apparent mass ``c2 = rho b^2 / 2`` but no aerodynamic damping or
    stiffness, and every lag root sits at ``s = 0``; roots near the origin
    (lags, rigid-body modes) then grow like ``V``, which a linear prediction
    from this point captures exactly.
    """
    n = GM.shape[-1]
    batch = GM.shape[:-2]
    Z = np.zeros(batch + (2 * n, 2 * n))
    Z[..., :n, n:] = np.eye(n)
    Mr = GM + 0.5 * rho * b * b * A2s
    Z[..., n:, :n] = -np.linalg.solve(Mr, GK)
    Z[..., n:, n:] = -np.linalg.solve(Mr, GB)
    s0 = np.linalg.eigvals(Z).reshape((-1, 2 * n))
    ws = w_struct.reshape((-1, 2 * n))
    C = np.abs(ws[:, :, None] - s0[:, None, :])
    j = C.argmin(axis=2)
    out = np.take_along_axis(s0, j, axis=1)
    for e in np.flatnonzero(~np.all(np.sort(j, axis=1) == np.arange(2 * n), axis=1)):
        r, c = linear_sum_assignment(C[e])
        out[e, r] = s0[e, c]
    return out.reshape(w_struct.shape)


def _default_grid(sweep, q_lo: float, q_hi: float, n_points: int) -> np.ndarray:
    if sweep.rho is not None:
        # Lag roots scale with V ~ sqrt(q): a uniform-V grid keeps steps even.
        V_lo, V_hi = np.sqrt(2 * q_lo / sweep.rho), np.sqrt(2 * q_hi / sweep.rho)
        return 0.5 * sweep.rho * np.linspace(V_lo, V_hi, n_points) ** 2
    return np.linspace(q_lo, q_hi, n_points)


class _Deflated:
    """A sweep whose eigenvalues leave out the stationary roots ``drop`` (see :func:`_stationary`)."""

    def __init__(self, sweep, drop: np.ndarray):
        self._sweep, self._drop = sweep, drop

    def __getattr__(self, name):
        return getattr(self._sweep, name)

    def eigvals(self, q):
        w = self._sweep.eigvals(q)
        return _without(w, np.broadcast_to(self._drop, w.shape[:-1] + self._drop.shape))


def _locus(sweep: "_Sweep", q_lo: float, q_hi: float, n_points: int, max_points: int):
    """Tracked locus from the reference point to ``q_hi`` plus the raw eigenvalues and branch columns."""
    # Branches are named at q = 0.  Matched: V = 0 there merges all lag roots
    # into s = 0, so the reference moves to a tiny q where they are distinct.
    q_ref = 0.0 if sweep.rho is None else 1e-8 * q_hi
    grid = _default_grid(sweep, q_ref, q_hi, n_points)
    if q_lo > grid[0] and not np.any(np.isclose(grid, q_lo, rtol=0, atol=1e-12 * q_hi)):
        grid = np.sort(np.append(grid, q_lo))
    W = sweep.eigvals(grid)
    infos, order, origin = sweep.identify(float(grid[0]), W[0])
    N = W.shape[1]
    stat = _stationary(W[:1], W[None, 1:])[0]
    keep = np.flatnonzero(~stat)
    if stat.any():
        # Stationary roots keep their value; the others are tracked without them.
        drop = W[0, stat]
        W = np.concatenate([W[:1, keep], _without(W[1:], np.broadcast_to(drop, (W.shape[0] - 1, drop.size)))])
        origin = None if origin is None else origin[keep]
        sweep = _Deflated(sweep, drop)
    q, W, P, n_bad = _track(sweep, grid, W, max_points, origin)
    ridx = np.empty((q.size, keep.size), dtype=int)
    ridx[0] = np.arange(keep.size)
    for i in range(P.shape[0]):
        ridx[i + 1] = P[i][ridx[i]]
    pos = np.full(N, -1)
    pos[keep] = np.arange(keep.size)
    roots = np.empty((q.size, N), complex)
    for j, c in enumerate(order):
        roots[:, j] = W[np.arange(q.size), ridx[:, pos[c]]] if pos[c] >= 0 else infos[j].root0
    locus = RootLocus(q=q, V=sweep.V(q), roots=roots, branches=tuple(infos), b=sweep.system.b,
                      rho=sweep.rho, unresolved_steps=n_bad)
    return locus, roots, np.broadcast_to(np.arange(N), roots.shape)


# ---------------------------------------------------------------------------
# crossings
# ---------------------------------------------------------------------------
def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-300)


def _root_at(A: np.ndarray, lam_pred: np.ndarray, x0: np.ndarray | None, fresh: bool):
    """Continue one root per matrix: the eigenpair of ``A[e]`` nearest ``lam_pred[e]``.

    Shifted inverse iteration at the predicted root (which picks the root
    nearest the prediction), then Rayleigh-quotient iterations.  Returns
    ``lam, x, ok``; ``ok`` is False where the residual did not reach round-off
    or the root moved further than its prediction allows, and the caller then
    falls back to a full eigenvalue solution.
    """
    E, N = A.shape[0], A.shape[-1]
    Ac = A.astype(complex)
    eye = np.eye(N)
    nrm = np.maximum(np.abs(A).sum(axis=(1, 2)), 1e-300)
    # A shift exactly on an eigenvalue would make the solve singular.
    sig = lam_pred + (1e-10 * nrm) * (1 + 1j)
    x = np.ones((E, N), complex) / np.sqrt(N) if x0 is None else _unit(x0.astype(complex))
    n_fixed = 3 if (fresh or x0 is None) else 1
    lam = sig.copy()
    res = np.full(E, np.inf)
    act = np.arange(E)
    for it in range(n_fixed + 4):
        try:
            y = np.linalg.solve(Ac[act] - sig[act, None, None] * eye, x[act, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            return lam, x, np.zeros(E, bool)
        xa = _unit(y)
        Ax = np.einsum("eij,ej->ei", Ac[act], xa)
        la = np.einsum("ei,ei->e", xa.conj(), Ax)
        x[act], lam[act] = xa, la
        res[act] = np.linalg.norm(Ax - la[:, None] * xa, axis=1) / nrm[act]
        if it + 1 >= n_fixed:
            act = act[res[act] >= 1e-13]
            if act.size == 0:
                break
            sig[act] = lam[act] + (1e-14 * nrm[act]) * (1 + 1j)
    ok = np.isfinite(lam) & (res < 1e-11)
    return lam, x, ok


def _root_by_eigvals(A, lam_pred):
    """Fallback of :func:`_root_at`: full eigen solution, the root nearest the prediction."""
    w, v = np.linalg.eig(A)
    j = np.abs(w - lam_pred[:, None]).argmin(axis=1)
    e = np.arange(A.shape[0])
    return w[e, j], _unit(v[e, :, j])


def _continue_root(A, lam_pred, x0, fresh, tol_move):
    """Root of ``A[e]`` nearest ``lam_pred[e]`` with its right eigenvector; see :func:`_root_at`."""
    lam, x, ok = _root_at(A, lam_pred, x0, fresh)
    ok &= np.abs(lam - lam_pred) <= tol_move
    if not np.all(ok):
        bad = np.flatnonzero(~ok)
        lam[bad], x[bad] = _root_by_eigvals(A[bad], lam_pred[bad])
    # A real branch (real prediction) stays real: complex arithmetic leaves a round-off Im.
    real = (lam_pred.imag == 0.0) & (np.abs(lam.imag) <= 1e-8 * np.abs(lam) + 1e-300)
    lam[real] = lam[real].real
    return lam, x


def _continue(mats, idx, q, lam_pred, x0, fresh, tol_move):
    """Root nearest ``lam_pred`` of the Eq. 14 matrices ``mats(idx, q)``; see :func:`_root_at`."""
    return _continue_root(mats(idx, q), lam_pred, x0, fresh, tol_move)


def _left_vector(A, lam, x):
    """Left eigenvectors ``u`` (``u^H A = lam u^H``) by one inverse iteration at the converged root."""
    N = A.shape[-1]
    nrm = np.maximum(np.abs(A).sum(axis=(1, 2)), 1e-300)
    sig = lam + (1e-13 * nrm) * (1 + 1j)
    AH = np.conj(np.swapaxes(A, -1, -2)).astype(complex) - np.conj(sig)[:, None, None] * np.eye(N)
    try:
        u = np.linalg.solve(AH, x[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        return None
    return _unit(u)


def _derivative(A, dA, lam, x):
    """``d lambda / dq = u^H A' x / u^H x`` (first-order eigenvalue perturbation); NaN where defective."""
    u = _left_vector(A, lam, x)
    if u is None:
        return np.full(lam.shape, np.nan + 0j)
    den = np.einsum("ei,ei->e", u.conj(), x)
    num = np.einsum("ei,eij,ej->e", u.conj(), dA, x)
    small = np.abs(den) < 1e-10
    with np.errstate(divide="ignore", invalid="ignore"):
        d = num / den
    d[small] = np.nan
    return d


def _newton(mats_d, qa, qb, la, lb, q_rtol, max_iter=40):
    """Locate ``Re lambda(q) = 0`` on tracked branches bracketed by ``(qa, la), (qb, lb)``, all at once.

    Safeguarded Newton iterations on ``f(q) = Re lambda(q)`` with the exact
    derivative of the eigenvalue (left/right eigenvectors and ``dA/dq`` of
    Eq. 14); a step leaving the current bracket, or a derivative of the wrong
    sign, falls back to an Illinois (modified regula falsi) step.  Each trial root is continued
    from the previous one (shifted inverse / Rayleigh-quotient iteration
    at the first-order prediction).  Stops when the Newton correction is
    below ``q_rtol / 2`` relative; quadratic convergence makes the final
    error far smaller.  ``mats_d(idx, q)`` returns the matrices and their
    ``q``-derivatives of events ``idx``.  Returns ``q_c, lambda_c, x_c,
    slope_c`` (``d Re lambda / dq``).
    """
    E = qa.size
    lo, hi = qa.astype(float).copy(), qb.astype(float).copy()
    flo, fhi = la.real.astype(float).copy(), lb.real.astype(float).copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(np.nan_to_num(flo / (flo - fhi), nan=0.5), 0.0, 1.0)
    q = lo + t * (hi - lo)
    pred = la + t * (lb - la)
    qc, lam_c, slope = q.copy(), pred.astype(complex).copy(), np.full(E, np.nan)
    act = np.arange(E)
    fresh = True
    x_c = None
    tol0 = 0.5 * np.abs(lb - la) + 1e-6 * np.abs(pred) + 1e-300
    real_br = (np.asarray(la).imag == 0.0) & (np.asarray(lb).imag == 0.0)
    wlo, whi = np.ones(E), np.ones(E)
    side = np.zeros(E, int)
    llo, lhi = la.astype(complex).copy(), lb.astype(complex).copy()
    tol_next = tol0.copy()
    for _ in range(max_iter):
        if act.size == 0:
            break
        A, dA = mats_d(act, q[act])
        if x_c is None:
            x_c = np.zeros((E, A.shape[-1]), complex)
        x0 = None if fresh else x_c[act]
        tol = tol0[act] if fresh else tol_next[act] + 1e-300
        lam, xa = _continue_root(A, pred[act], x0, fresh, tol)
        fresh = False
        d = _derivative(A, dA, lam, xa)
        # A real branch stays real: drop the round-off imaginary part of its derivative.
        d = np.where(real_br[act], d.real, d)
        f = lam.real
        qa_ = q[act]
        # Bracket update: the trial replaces the end with the same sign.
        same_lo = np.sign(f) == np.sign(flo[act])
        lo[act] = np.where(same_lo, qa_, lo[act])
        flo[act] = np.where(same_lo, f, flo[act])
        llo[act] = np.where(same_lo, lam, llo[act])
        hi[act] = np.where(~same_lo, qa_, hi[act])
        fhi[act] = np.where(~same_lo, f, fhi[act])
        lhi[act] = np.where(~same_lo, lam, lhi[act])
        # Illinois weights for the fallback: an end retained twice has its value halved.
        whi[act] = np.where(same_lo, np.where(side[act] == -1, 0.5 * whi[act], 1.0), 1.0)
        wlo[act] = np.where(~same_lo, np.where(side[act] == 1, 0.5 * wlo[act], 1.0), 1.0)
        side[act] = np.where(same_lo, -1, 1)
        dr = d.real
        with np.errstate(divide="ignore", invalid="ignore"):
            qn = qa_ - f / dr
            fl_, fh_ = flo[act] * wlo[act], fhi[act] * whi[act]
            sec = lo[act] - fl_ * (hi[act] - lo[act]) / (fh_ - fl_)
        okn = np.isfinite(qn) & (qn > lo[act]) & (qn < hi[act])
        sec = np.where(np.isfinite(sec) & (sec > lo[act]) & (sec < hi[act]), sec, 0.5 * (lo[act] + hi[act]))
        qn = np.where(okn, qn, sec)
        dq = qn - qa_
        x_c[act] = xa
        lam_c[act] = np.where(okn, lam + d * dq, lam)
        slope[act] = dr
        done = (np.abs(dq) <= 0.5 * q_rtol * np.abs(qn)) & okn
        done |= (f == 0.0)
        done |= (hi[act] - lo[act]) <= 0.5 * q_rtol * np.maximum(np.abs(hi[act]), 1e-300)
        qn = np.where(f == 0.0, qa_, qn)
        qc[act] = qn
        q[act] = qn
        # Newton steps predict the root to first order; fallback steps (far from the
        # local linearization, e.g. across a kink of Re lambda near a coalescence)
        # interpolate between the bracket ends.
        with np.errstate(divide="ignore", invalid="ignore"):
            ti = np.clip(np.nan_to_num((qn - lo[act]) / (hi[act] - lo[act]), nan=0.5), 0.0, 1.0)
        p_int = llo[act] + ti * (lhi[act] - llo[act])
        pred[act] = np.where(okn & np.isfinite(d), lam + d * dq, p_int)
        tol_next[act] = np.where(okn, 1e-3 * np.abs(pred[act]) + 1e-3 * tol0[act],
                                 0.5 * np.abs(lhi[act] - llo[act]) + 1e-6 * np.abs(pred[act]))
        act = act[~done]
    return qc, lam_c, x_c, slope


def _refine(mats, N, qa, qb, la, lb, axis, floor, q_rtol, max_iter=100):
    """Bisection of the predicate ``Re lambda > floor`` for axis events (an undamped branch leaving ``Re = 0``).

    ``qa < qb`` bracket each event, ``la, lb`` are the branch roots there;
    the branch sits on ``Re = 0`` at one end, e.g. an undamped coalescence
    where ``Re`` grows like ``sqrt(q - q_c)``, so no derivative exists at the
    crossing.  Stops at ``|dq| / q <= q_rtol / 2``.  Returns ``q_c, lambda, x``.
    """
    E = qa.size
    lo, hi = qa.astype(float).copy(), qb.astype(float).copy()
    llo, lhi = la.astype(complex).copy(), lb.astype(complex).copy()
    unstable_hi = lhi.real > floor
    have_lo = np.zeros(E, bool)
    have_hi = np.zeros(E, bool)
    Xlo = np.ones((E, N), complex)
    Xhi = Xlo.copy()
    active = (hi - lo) > 0.5 * q_rtol * np.maximum(hi, 1e-300)
    for _ in range(max_iter):
        act = np.flatnonzero(active)
        if act.size == 0:
            break
        qt = 0.5 * (lo[act] + hi[act])
        pred = 0.5 * (llo[act] + lhi[act])
        x0 = Xhi[act]
        have = have_hi[act] | have_lo[act]
        tol_move = 0.5 * np.abs(lhi[act] - llo[act]) + 1e-6 * np.abs(pred) + 1e-300
        lam, x = _continue(mats, act, qt, pred, x0, fresh=not np.all(have), tol_move=tol_move)
        go_hi = (lam.real > floor[act]) == unstable_hi[act]
        ih, il = act[go_hi], act[~go_hi]
        hi[ih], lhi[ih], Xhi[ih], have_hi[ih] = qt[go_hi], lam[go_hi], x[go_hi], True
        lo[il], llo[il], Xlo[il], have_lo[il] = qt[~go_hi], lam[~go_hi], x[~go_hi], True
        done = (hi[act] - lo[act]) <= 0.5 * q_rtol * np.maximum(hi[act], 1e-300)
        active[act[done]] = False
    qc = np.where(unstable_hi, hi, lo)
    lam_c = np.where(unstable_hi, lhi, llo)
    x_c = np.where(unstable_hi[:, None], Xhi, Xlo)
    have_c = np.where(unstable_hi, have_hi, have_lo)
    miss = np.flatnonzero(~have_c)
    if miss.size:
        tol_move = 1e-6 * np.abs(lam_c[miss]) + 1e-300
        lam_c[miss], x_c[miss] = _continue(mats, miss, qc[miss], lam_c[miss], None, True, tol_move)
    return qc, lam_c, x_c


def _slope(sweep, qc, lam) -> float:
    """``d Re(lambda)/dq`` at ``qc`` from left/right eigenvectors and the exact ``dA/dq``."""
    A, dA = sweep.paired_d(None, np.array([qc]))
    lam_a = np.array([lam], complex)
    lam_r, x = _continue_root(A, lam_a, None, True, 1e-6 * np.abs(lam_a) + 1e-300)
    return float(_derivative(A, dA, lam_r, x)[0].real)


def _classify(lam: complex, scale: float) -> str:
    """Divergence for a real root, or a root at the origin to round-off (a coalescence at s = 0)."""
    if lam.imag == 0.0 or abs(lam) <= 1e-5 * max(scale, 1e-300):
        return "divergence"
    return "flutter"


def _in_k_range(kind, k, k_range) -> bool:
    if k_range is None or kind == "divergence":
        return True
    return k_range[0] - 1e-12 <= k <= k_range[1] + 1e-12


def _sign_changes(locus, W):
    """Events ``(i0, i1, j, how, up)``: branch ``j`` enters or leaves ``Re > 0`` between points ``i0, i1``.

    Sign changes through ``Re = 0`` are bracketed for the Newton location.  A
    real part that is numerically zero (an undamped system's roots sit on the
    axis) counts as "not unstable": the event is then the point where the
    branch leaves or regains the axis, with ``i1 = i0 + 1``.
    """
    fl = 1e-9 * np.maximum(np.abs(W).max(axis=1), 1e-300)
    S = _sign(locus.roots.real, fl[:, None])
    nq = S.shape[0]
    out = []
    # Only branches that ever leave the stable half-plane or sit on the axis can have events.
    cand = np.flatnonzero(np.any(S >= 0, axis=0))
    for j in cand:
        s = S[:, j]
        nz = np.flatnonzero(s)
        for a, c in zip(nz[:-1], nz[1:]):
            if s[a] != s[c]:
                out.append((int(a), int(c), int(j), "sign", s[c] > 0))
        for i in np.flatnonzero(s == 0):
            if i + 1 < nq and s[i + 1] > 0:
                before = nz[nz < i]
                if before.size == 0 or s[before[-1]] > 0:
                    out.append((int(i), int(i + 1), int(j), "axis", True))
            if i >= 1 and s[i - 1] > 0:
                after = nz[nz > i]
                if after.size == 0 or s[after[0]] > 0:
                    out.append((int(i - 1), int(i), int(j), "axis", False))
    return out


def _crossings_on_locus(sweep, locus, W, idx, q_lo, q_hi, q_rtol):
    sys_ = sweep.system
    n, b = sys_.n, sys_.b
    q = locus.q
    # Gather the events that need locating, then locate all of them at once.
    events, sg, ax = [], [], []
    for i0, i1, j, how, up in _sign_changes(locus, W):
        if q[i1] <= q_lo or q[i0] >= q_hi:
            continue
        la, lb = locus.roots[i0, j], locus.roots[i1, j]
        # A complex pair crosses together: keep the member in the upper half-plane.
        if la.imag < 0 and lb.imag < 0:
            continue
        if how == "sign" and i1 - i0 > 1:
            # The branch sat on the axis (to round-off) at the points in between.
            im = i1 - 1 if i1 - i0 > 2 else i0 + 1
            events.append((i0, i1, j, up, "on", im))
        elif how == "sign":
            events.append((i0, i1, j, up, "sign", len(sg)))
            sg.append((q[i0], q[i1], la, lb))
        else:
            events.append((i0, i1, j, up, "axis", len(ax)))
            ax.append((q[i0], q[i1], la, lb, how == "axis", _re_floor(W[i0])))
    if sg:
        qa, qb, la, lb = (np.array(c) for c in zip(*sg))
        qc_s, lam_s, vec_s, slope_s = _newton(sweep.paired_d, qa.astype(float), qb.astype(float),
                                              la.astype(complex), lb.astype(complex), q_rtol)
    if ax:
        qa, qb, la, lb, axis, fl = (np.array(c) for c in zip(*ax))
        qc_a, lam_a, vec_a = _refine(sweep.paired, sweep.N, qa.astype(float), qb.astype(float),
                                     la.astype(complex), lb.astype(complex), axis.astype(bool),
                                     fl.astype(float), q_rtol)
    found = []
    for i0, i1, j, up, how, r in events:
        if how == "sign":
            qc, lam, vec, slope = float(qc_s[r]), complex(lam_s[r]), vec_s[r], float(slope_s[r])
        elif how == "axis":
            qc, lam, vec, slope = float(qc_a[r]), complex(lam_a[r]), vec_a[r], None
        else:
            qc, lam = float(q[r]), complex(locus.roots[r, j])
            lam_r, vec = _continue_root(sweep.paired(None, np.array([qc])), np.array([lam]), None, True,
                                        np.array([1e-6 * abs(lam) + 1e-300]))
            vec, slope = vec[0], None
        if qc < q_lo or qc > q_hi:
            continue
        scale = np.abs(W[i0]).max()
        if lam.imag < 0:
            if _classify(lam, scale) == "flutter":
                continue
            lam = lam.conjugate()
        Vc = float(sweep.V(qc))
        kind = _classify(lam, scale)
        if kind == "divergence":
            lam = complex(lam.real, 0.0) if abs(lam.imag) <= 1e-12 * max(scale, 1e-300) else lam
        omega = 0.0 if kind == "divergence" else abs(lam.imag)
        k = omega * b / Vc if Vc > 0 else float("inf")
        if slope is None:
            slope = _slope(sweep, qc, lam)
        direction = "destabilizing" if up else "stabilizing"
        xi = np.abs(vec[:n])
        part = xi / max(xi.max(), 1e-300)
        br = locus.branches[j]
        found.append(Crossing(
            kind=kind, direction=direction, q=float(qc), V=Vc, rho=sweep.rho,
            omega=float(omega), freq_hz=float(omega / (2 * np.pi)), k=float(k),
            eigenvalue=complex(lam), slope=float(slope), mode=br.mode, branch_kind=br.kind,
            branch_omega0=br.omega0, participation=part,
            valid=_in_k_range(kind, k, sys_.k_range), method=sweep.method, q_rtol=q_rtol,
        ))
    found.sort(key=lambda c: c.q)
    valid = tuple(c for c in found if c.valid)
    spurious = tuple(c for c in found if not c.valid)
    return valid, spurious


# ---------------------------------------------------------------------------
# public entry points
# ---------------------------------------------------------------------------
def _check_counts(n_points, max_points, q_rtol):
    if int(n_points) != n_points or n_points < 3:
        raise ValueError(f"n_points: must be an integer >= 3, got {n_points}")
    if max_points is not None and (int(max_points) != max_points or max_points < n_points):
        raise ValueError(f"max_points: must be an integer >= n_points, got {max_points}")
    if not (0.0 < float(q_rtol) < 1e-1):
        raise ValueError(f"q_rtol: must lie in (0, 0.1), got {q_rtol}")


def root_locus(system: AeroelasticSystem, q_range=None, *, V_range=None, condition: str = "nonmatched",
               V=None, rho=None, n_points: int = _N_POINTS, max_points: int | None = None) -> RootLocus:
    """Tracked root locus of Eq. 14 over a dynamic-pressure sweep.

    Parameters
    ----------
    system : AeroelasticSystem
        Structural matrices and Eq. 13 approximation.
    q_range : (float, float), optional
        ``(q_min, q_max)``; the locus is tracked from ``q = 0`` (matched: a
        tiny ``q``) so every branch carries its ``q = 0`` identity.
    V_range : (float, float), optional
        Matched conditions only: airspeed range instead of ``q_range``.
    condition : {"nonmatched", "matched"}
        Fixed ``V`` with variable ``q``, or fixed ``rho`` with ``q = rho V^2/2``.
    V : float, optional
        Airspeed for non-matched conditions.
    rho : float, optional
        Density for matched conditions.
    n_points : int, optional
        Initial grid size (uniform in ``q``, or in ``V`` when matched, default
        25); steps are refined where the assignment is ambiguous, so the grid
        only has to resolve the branches' shape, not the crossings.
    max_points : int, optional
        Cap on grid size after refinement (default ``20 * n_points``).

    Returns
    -------
    RootLocus

    Raises
    ------
    ValueError
        On invalid arguments.

    Examples
    --------
    >>> import numpy as np
    >>> from app.numerics.statespace import AeroelasticSystem
    >>> z = np.zeros((1, 1))
    >>> sys_ = AeroelasticSystem(np.eye(1), z, np.eye(1), z + 1.0, z, z,
    ...                          np.zeros((1, 0)), np.zeros((0, 1)), np.zeros(0), b=1.0)
    >>> loc = root_locus(sys_, (0.0, 3.0), V=1.0, n_points=4)
    >>> np.round(loc.mode(1)[[0, -1]], 6)
    array([0.+1.j, 0.+2.j])
    """
    sweep = _sweep_from_args(system, condition, V, rho)
    q_lo, q_hi = _q_bounds(sweep, q_range, V_range)
    max_points = 20 * n_points if max_points is None else max_points
    _check_counts(n_points, max_points, 1e-6)
    return _locus(sweep, q_lo, q_hi, int(n_points), int(max_points))[0]


def find_crossings(system: AeroelasticSystem, q_range=None, *, V_range=None, condition: str = "nonmatched",
                   V=None, rho=None, n_points: int = _N_POINTS, max_points: int | None = None,
                   q_rtol: float = 1e-6) -> tuple[tuple[Crossing, ...], tuple[Crossing, ...], RootLocus]:
    """Every crossing of the imaginary axis in the range, ordered by ``q``.

    Each crossing is bracketed on the tracked branch and located by
    safeguarded Newton iterations to ``|dq| / q <= q_rtol``, independent of
    the grid.

    Parameters
    ----------
    system, q_range, V_range, condition, V, rho, n_points, max_points :
        As in :func:`root_locus`.
    q_rtol : float, optional
        Relative tolerance on the crossing dynamic pressure.

    Returns
    -------
    crossings : tuple of Crossing
        Crossings within the aerodynamic data's ``k_range``.
    spurious : tuple of Crossing
        Crossings outside it (flagged, not flutter).
    locus : RootLocus

    Raises
    ------
    ValueError
        On invalid arguments.

    Examples
    --------
    >>> import numpy as np
    >>> from app.numerics.statespace import AeroelasticSystem
    >>> z = np.zeros((1, 1))
    >>> sys_ = AeroelasticSystem(np.eye(1), z + 0.1, np.eye(1), z - 1.0, z, z,
    ...                          np.zeros((1, 0)), np.zeros((0, 1)), np.zeros(0), b=1.0)
    >>> c, _, _ = find_crossings(sys_, (0.0, 2.0), V=1.0)
    >>> c[0].kind, round(c[0].q, 6)
    ('divergence', 1.0)
    """
    sweep = _sweep_from_args(system, condition, V, rho)
    q_lo, q_hi = _q_bounds(sweep, q_range, V_range)
    max_points = 20 * n_points if max_points is None else max_points
    _check_counts(n_points, max_points, q_rtol)
    locus, W, idx = _locus(sweep, q_lo, q_hi, int(n_points), int(max_points))
    valid, spurious = _crossings_on_locus(sweep, locus, W, idx, q_lo, q_hi, float(q_rtol))
    return valid, spurious, locus


def flutter_search(system: AeroelasticSystem, q_range=None, *, V_range=None, condition: str = "nonmatched",
                   V=None, rho=None, n_points: int = _N_POINTS, max_points: int | None = None,
                   q_rtol: float = 1e-6) -> FlutterResult:
    """Open-loop flutter and divergence search on Eq. 14 with variable ``q``.

    The validated entry point of this module: tracks the root locus,
    locates every crossing (flutter, divergence, both directions) and
    separates crossings outside the aerodynamic data's ``k_range``.

    Parameters
    ----------
    system, q_range, V_range, condition, V, rho, n_points, max_points, q_rtol :
        As in :func:`find_crossings`.

    Returns
    -------
    FlutterResult

    Raises
    ------
    ValueError
        On invalid arguments.

    Examples
    --------
    >>> import numpy as np
    >>> from app.numerics.statespace import AeroelasticSystem
    >>> GM, GB, GK = np.eye(2), 0.02 * np.eye(2), np.diag([1.0, 4.0])
    >>> A0 = np.array([[0.0, 1.0], [-1.0, 0.0]])   # non-conservative coupling
    >>> z = np.zeros((2, 2))
    >>> sys_ = AeroelasticSystem(GM, GB, GK, A0, z, z, np.zeros((2, 0)),
    ...                          np.zeros((0, 2)), np.zeros(0), b=1.0)
    >>> res = flutter_search(sys_, (0.0, 3.0), V=1.0)
    >>> f = res.flutter
    >>> round(f.q, 4), round(f.omega, 4)   # q_F = sqrt(0.02^2 * 2.5 + 1.5^2)
    (1.5003, 1.5811)
    """
    crossings, spurious, locus = find_crossings(
        system, q_range, V_range=V_range, condition=condition, V=V, rho=rho,
        n_points=n_points, max_points=max_points, q_rtol=q_rtol,
    )
    return FlutterResult(crossings=crossings, spurious=spurious, root_locus=locus)


# ---------------------------------------------------------------------------
# batched sweep over structural variations
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class FlutterSweepResult:
    """Stability boundaries of many structural variations sharing one Eq. 13 model.

    Entry ``i`` of every array belongs to variation ``i`` (``GM[i], GB[i],
    GK[i]``, Eqs. 16, 17, 21).  NaN (or ``-1`` for mode numbers) where no
    such crossing lies in the range.

    Attributes
    ----------
    q_F, V_F : ndarray, shape (N_var,)
        Lowest destabilizing flutter crossing inside the aerodynamic data's
        ``k_range`` (as :attr:`FlutterResult.flutter`).
    omega_F, freq_hz_F, k_F : ndarray, shape (N_var,)
        Its frequency (rad/s, Hz) and reduced frequency ``omega_F b / V_F``.
    mode : ndarray of int, shape (N_var,)
        Structural mode number (``q = 0`` identity) of the flutter branch;
        -1 for none or for a lag branch.
    q_D, V_D : ndarray, shape (N_var,)
        Lowest destabilizing divergence crossing.
    mode_D : ndarray of int, shape (N_var,)
        Mode number of the divergence branch (-1 for none or a lag branch).
    n_crossings : ndarray of int, shape (N_var,)
        Number of valid crossings of any kind and direction in the range
        (``len(FlutterResult.crossings)``).
    unresolved_steps : ndarray of int, shape (N_var,)
        Grid steps whose assignment stayed ambiguous at the refinement limit.
    q : ndarray, shape (n_q,)
        The shared grid the crossings were bracketed on.
    q_rtol : float
        Relative tolerance to which every crossing was located.
    """

    q_F: np.ndarray
    V_F: np.ndarray
    omega_F: np.ndarray
    freq_hz_F: np.ndarray
    k_F: np.ndarray
    mode: np.ndarray
    q_D: np.ndarray
    V_D: np.ndarray
    mode_D: np.ndarray
    n_crossings: np.ndarray
    unresolved_steps: np.ndarray
    q: np.ndarray
    q_rtol: float

    @property
    def mode_F(self) -> np.ndarray:
        """Alias of :attr:`mode`."""
        return self.mode


@dataclass
class _Batch(_FlightPath):
    """Eq. 14 of ``N_var`` structural variations with shared aerodynamics."""

    GM: np.ndarray  # (N_var, n, n) generalized mass, Eq. 16
    GB: np.ndarray  # (N_var, n, n) generalized damping, Eq. 15 or 21
    GK: np.ndarray  # (N_var, n, n) generalized stiffness, Eq. 17
    A0s: np.ndarray  # structural n x n block of Q(0) (Eq. 13)
    A1s: np.ndarray
    A2s: np.ndarray
    D: np.ndarray
    Es: np.ndarray  # structural columns E_b of Eq. 13
    R: np.ndarray
    b: float
    V_fixed: float | None
    rho: float | None

    @property
    def n(self) -> int:
        return self.GM.shape[-1]

    @property
    def N(self) -> int:
        return 2 * self.n + self.R.size

    def _coeffs(self, q):
        return _flight_coeffs(self.rho, self.b, q, self.V(q))

    def grid(self, q):
        """Eq. 14 for every variation at every ``q``, shape (N_var, n_q, N, N)."""
        q = np.asarray(q, dtype=float)
        c1, c2, vb = self._coeffs(q)
        return _assemble(self.GM, self.GB, self.GK, self.A0s, self.A1s, self.A2s, self.D, self.Es, self.R,
                         q, c1, c2, vb)

    def pairs(self, var, q):
        """Eq. 14 of variation ``var[e]`` at ``q[e]``, shape (E, N, N)."""
        q = np.asarray(q, dtype=float)
        c1, c2, vb = self._coeffs(q)
        return _assemble_paired(self.GM[var], self.GB[var], self.GK[var], self.A0s, self.A1s, self.A2s,
                                self.D, self.Es, self.R, q, c1, c2, vb)

    def pairs_d(self, var, q):
        """Eq. 14 of variation ``var[e]`` at ``q[e]`` and its ``q``-derivative along the sweep."""
        q = np.asarray(q, dtype=float)
        c1, c2, vb = self._coeffs(q)
        dc1, dc2, dvb = _dcoeffs(self.rho, self.b, self.V(q))
        return _assemble_paired_dq(self.GM[var], self.GB[var], self.GK[var], self.A0s, self.A1s, self.A2s,
                                   self.D, self.Es, self.R, q, c1, c2, vb, dc1, dc2, dvb)

    def subset(self, sl) -> "_Batch":
        """The variations ``sl`` (a slice) of this batch."""
        return _Batch(self.GM[sl], self.GB[sl], self.GK[sl], self.A0s, self.A1s, self.A2s, self.D, self.Es,
                      self.R, self.b, self.V_fixed, self.rho)

    def identify(self, q_ref: float) -> np.ndarray:
        """Roots at ``q_ref`` in branch order, shape (N_var, N); see :func:`_identify_batch`."""
        return _identify_batch(self, q_ref)[0]

    def origin(self, W0: np.ndarray) -> np.ndarray:
        """Matched flight: the virtual ``V = 0`` roots in the branch order of ``W0`` (lag roots at 0)."""
        H = np.zeros(W0.shape, complex)
        H[:, :2 * self.n] = _origin_roots(self.GM, self.GB, self.GK, self.A2s, self.rho, self.b, W0[:, :2 * self.n])
        return H


def _undamped_modes_batch(GM, GK):
    """Batched :func:`_undamped_modes`: ``omega (N_var, n)``, ``chi (N_var, n, n)``."""
    sym = np.allclose(GM, np.swapaxes(GM, -1, -2)) and np.allclose(GK, np.swapaxes(GK, -1, -2))
    if sym:
        L = np.linalg.cholesky(GM)
        Li = np.linalg.inv(L)
        S = Li @ GK @ np.swapaxes(Li, -1, -2)
        lam, U = np.linalg.eigh(0.5 * (S + np.swapaxes(S, -1, -2)))
        chi = np.swapaxes(Li, -1, -2) @ U
    else:
        lam, chi = np.linalg.eig(np.linalg.solve(GM, GK))
        order = np.argsort(lam.real, axis=-1)
        lam = np.take_along_axis(lam.real, order, axis=-1)
        chi = np.take_along_axis(chi.real, order[:, None, :], axis=-1)
        chi = chi / np.sqrt(np.einsum("vij,vik,vkj->vj", chi, GM, chi))[:, None, :]
    return np.sqrt(np.maximum(lam, 0.0)), chi


def _identify_batch(bt: _Batch, q_ref: float) -> np.ndarray:
    """Roots at ``q_ref`` in branch order, shape (N_var, N).

    Columns are ``[mode 1 upper, mode 1 lower, mode 2 upper, ..., lag 0,
    lag 1, ...]`` as the :class:`BranchInfo` order of :func:`_identify`.
    At ``q_ref`` (0, or a tiny ``q`` when matched) Eq. 14 decouples into the
    structural roots of Eq. 18 and the lag roots ``(V/b) R``, so no
    ``N x N`` eigenvectors are needed: the ``2n`` structural eigenvectors
    are correlated with the undamped modes of Eq. 23 as :func:`_identify`
    does.
    """
    n, nv = bt.n, bt.GM.shape[0]
    V_ref = float(bt.V(np.array(q_ref)))
    c1, c2, _ = bt._coeffs(np.array([q_ref]))
    Mr = bt.GM + c2[0] * bt.A2s
    Br = bt.GB + c1[0] * bt.A1s
    Kr = bt.GK + q_ref * bt.A0s
    Z = np.zeros((nv, 2 * n, 2 * n))
    Z[:, :n, n:] = np.eye(n)
    Z[:, n:, :n] = -np.linalg.solve(Mr, Kr)
    Z[:, n:, n:] = -np.linalg.solve(Mr, Br)
    w, v = np.linalg.eig(Z)
    omega, chi = _undamped_modes_batch(bt.GM, bt.GK)
    xi = v[:, :n, :]
    num = np.abs(np.swapaxes(chi, -1, -2) @ bt.GM @ xi) ** 2
    den = np.real(np.einsum("vij,vik,vkj->vj", xi.conj(), bt.GM, xi))
    corr = num / np.maximum(den, 1e-300)[:, None, :]  # (N_var, n modes, 2n roots)
    mode_of = corr.argmax(axis=1)
    counts = np.stack([(mode_of == j).sum(axis=1) for j in range(n)], axis=1)
    # Per-root best modes are the optimal two-roots-per-mode assignment when
    # they give every mode two roots; otherwise solve the assignment.
    for iv in np.flatnonzero(np.any(counts != 2, axis=1)):
        cost = 1.0 - np.vstack([corr[iv], corr[iv]])
        r, c = linear_sum_assignment(cost)
        mode_of[iv, c] = r % n
    order = np.lexsort((-w.real, -w.imag, mode_of), axis=-1)
    ws = np.take_along_axis(w, order, axis=-1)
    lags = np.broadcast_to((V_ref / bt.b) * bt.R.astype(complex), (nv, bt.R.size))
    return np.concatenate([ws, lags], axis=1), omega


def _chain(bt: _Batch, var, H, T, nh, qa, qb, wb, depth, dq_min, drop=None):
    """Assignment of the tracked branches (history ``H`` at ``T``, newest at ``qa``) to the raw roots ``wb`` at ``qb``.

    ``H`` (E, 3, N) holds the branch roots at up to three previous points
    (``nh`` of them valid, newest last), ``T`` their grid variable.  Each
    branch is predicted at ``qb`` (:func:`_extrapolate`) and matched by
    :func:`_step_match`; unclear steps are split (eigenvalues only, all
    pairs at once) down to a depth limit.  Returns ``p`` (E, N), branch
    ``j`` being root ``wb[p[j]]``, and an ``unresolved`` flag per pair.
    ``drop`` (E, k) are stationary roots left out of the tracking (see
    :func:`_stationary`); the midpoint eigenvalues lose them too.
    """
    wa = H[:, 2]
    pred = _extrapolate(T, H, nh, bt.t(qb))
    (sep_a, rep_a), (sep_b, rep_b) = _spacing(wa), _spacing(wb)
    p, ratio, step, sign, perm, det = _step_match(wa, wb, pred, sep_a, sep_b, rep_a, rep_b)
    unclear = _unclear(ratio, step, sign, perm)
    tb = bt.t(qb)
    e = np.flatnonzero(unclear)
    if e.size:
        pe, ok = _resolve_pairs(H[e], T[e], nh[e], wb[e], tb[e], p[e], *(x[e] for x in det))
        e, pe = e[ok], pe[ok]
        p[e], unclear[e], perm[e] = pe, False, True
    unresolved = np.zeros(wa.shape[0], bool)
    split = np.flatnonzero(unclear & (qb - qa > dq_min))
    if depth >= _SWEEP_DEPTH:
        split = split[:0]
    unresolved[np.flatnonzero(unclear)] = True
    if split.size:
        qm = 0.5 * (qa[split] + qb[split])
        sv = var[split]
        wm = np.linalg.eigvals(bt.pairs(sv, qm))
        ds = None if drop is None else drop[split]
        if ds is not None:
            wm = _without(wm, ds)
        Hs, Ts, ns = H[split], T[split], nh[split]
        p1, u1 = _chain(bt, sv, Hs, Ts, ns, qa[split], qm, wm, depth + 1, dq_min, ds)
        wm_b = np.take_along_axis(wm, p1, axis=1)
        H2 = np.concatenate([Hs[:, 1:], wm_b[:, None]], axis=1)
        T2 = np.concatenate([Ts[:, 1:], bt.t(qm)[:, None]], axis=1)
        p2, u2 = _chain(bt, sv, H2, T2, np.minimum(ns + 1, 3), qm, qb[split], wb[split], depth + 1, dq_min, ds)
        p[split] = p2
        unresolved[split] = u1 | u2
        perm[split] = True
    for e in np.flatnonzero(~perm):
        p[e] = _assign(wb[e], pred[e])
    return p, unresolved


def _sweep_inputs(GM, GB, GK, A0, A1, A2, D, E, R, b, condition, V, rho):
    GM, GB, GK = _structural(GM, GB, GK)
    n = GM.shape[-1]
    shp = (-1, n, n)
    GM, GB, GK = (np.ascontiguousarray(X.reshape(shp)) for X in (GM, GB, GK))
    A0, A1, A2, D, E, R = _aero(A0, A1, A2, D, E, R, n)
    b = _positive_scalar(b, "b")
    if condition == "nonmatched":
        if V is None:
            raise ValueError("V: the airspeed is required for condition='nonmatched'")
        Vf, rh = _positive_scalar(V, "V"), None
    elif condition == "matched":
        if rho is None:
            raise ValueError("rho: the density is required for condition='matched'")
        Vf, rh = None, _positive_scalar(rho, "rho")
    else:
        raise ValueError(f"condition: must be 'nonmatched' or 'matched', got {condition!r}")
    return _Batch(GM, GB, GK, A0[:, :n], A1[:, :n], A2[:, :n], D, E[:, :n], R, b, Vf, rh)


def _stationary(W0: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Columns of ``W0`` (N_var, N) that recur, to round-off, among the roots ``W`` (N_var, n_q, N) at every point.

    Such roots do not depend on ``q`` (e.g. the uncontrollable difference
    modes of identical actuators fed one command): they never cross the
    axis and need no tracking.  A value repeated ``m`` times in ``W0`` but
    found only ``k < m`` times at some point (a moving root leaving from the
    stationary ones) marks ``k`` of its columns.
    """
    tol = _COINCIDENT * np.maximum(np.abs(W0).max(axis=1), 1e-300)[:, None, None]
    C0 = np.abs(W0[:, :, None] - W0[:, None, :]) <= tol
    rank = np.tril(C0, k=-1).sum(axis=2)  # earlier columns with the same value
    cnt = C0.sum(axis=2)
    ne, nq, N = W.shape
    step = max(1, (1 << 18) // max(ne * N * N, 1))  # grid points per pass, bounding the temporary
    for i in range(0, nq, step):
        near = np.abs(W[:, i:i + step, :, None] - W0[:, None, None, :]) <= tol[:, None]
        cnt = np.minimum(cnt, near.sum(axis=2).min(axis=1))
        if not cnt.any():
            break
    return rank < cnt


def _without(w: np.ndarray, drop: np.ndarray) -> np.ndarray:
    """``w`` (..., N) without, per row, the root nearest each of ``drop`` (..., k): shape (..., N - k)."""
    w = w.copy()
    gone = np.zeros(w.shape, bool)
    for j in range(drop.shape[-1]):
        d = np.where(gone, np.inf, np.abs(w - drop[..., j:j + 1]))
        np.put_along_axis(gone, d.argmin(axis=-1)[..., None], True, axis=-1)
    return w[~gone].reshape(w.shape[:-1] + (w.shape[-1] - drop.shape[-1],))


def _track_batch(bt: _Batch, grid: np.ndarray, W0: np.ndarray, chunk: int = 256):
    """Tracked branch roots of every variation on the shared grid, shape (N_var, n_q, N), and unresolved counts.

    Eigenvalues of every variation at every grid point come from stacked
    :func:`numpy.linalg.eigvals` calls (in chunks of variations to bound
    memory); steps are matched one after the other, vectorized over the
    variations, with the branch predictions of :func:`_chain`.  Stationary
    roots (:func:`_stationary`; the same number in every variation of a
    chunk) are left out of the matching and keep their value.
    """
    nv, N = W0.shape
    nq = grid.size
    roots = np.empty((nv, nq, N), complex)
    roots[:, 0] = W0
    unresolved = np.zeros(nv, int)
    dq_min = 1e-8 * float(grid[-1] - grid[0])
    tg = bt.t(grid)
    matched = bt.rho is not None
    for c0 in range(0, nv, chunk):
        sl = slice(c0, min(c0 + chunk, nv))
        var = np.arange(sl.start, sl.stop)
        ne = var.size
        sub = bt.subset(sl)
        W = np.linalg.eigvals(sub.grid(grid[1:]))  # (ne, nq - 1, N)
        w0 = W0[sl]
        origin = sub.origin(w0) if matched else None
        stat = _stationary(w0, W)
        k = stat.sum(axis=1)
        keep = None
        drop = None
        if k.max() > 0 and k.min() == k.max():
            keep = np.nonzero(~stat)[1].reshape(ne, N - k[0])
            drop = w0[stat].reshape(ne, k[0])
            roots[sl, 1:] = w0[:, None, :]  # stationary columns keep their value
            W = _without(W, drop[:, None, :])
            w0 = np.take_along_axis(w0, keep, axis=1)
            if matched:
                origin = np.take_along_axis(origin, keep, axis=1)
        Nt = w0.shape[1]
        H = np.zeros((ne, 3, Nt), complex)
        T = np.zeros((ne, 3))
        H[:, 2] = w0
        T[:, 2] = tg[0]
        nh = np.ones(ne, int)
        if matched:
            # Virtual point at V = 0: the lag roots start at s = 0 and grow like V.
            H[:, 1] = origin
            T[:, 1] = 0.0
            nh[:] = 2
        lvar = np.arange(ne)
        for i in range(nq - 1):
            p, u = _chain(sub, lvar, H, T, nh, np.full(ne, grid[i]), np.full(ne, grid[i + 1]), W[:, i],
                          0, dq_min, drop)
            wt = np.take_along_axis(W[:, i], p, axis=1)
            if keep is None:
                roots[sl, i + 1] = wt
            else:
                np.put_along_axis(roots[sl, i + 1], keep, wt, axis=1)
            unresolved[sl] += u
            H = np.concatenate([H[:, 1:], wt[:, None]], axis=1)
            T = np.concatenate([T[:, 1:], np.full((ne, 1), tg[i + 1])], axis=1)
            nh = np.minimum(nh + 1, 3)
    return roots, unresolved


def flutter_sweep(GM, GB, GK, A0, A1, A2, D, E, R, b, q_range=None, *, V_range=None,
                  condition: str = "nonmatched", V=None, rho=None, k_range=None,
                  n_points: int = _N_POINTS_SWEEP, q_rtol: float = 1e-6,
                  workers: int | None = None) -> FlutterSweepResult:
    """Flutter and divergence boundaries of many structural variations at once.

    The batched counterpart of :func:`flutter_search` for the paper's use
    case: one Eq. 13 aerodynamic model, many actual structures (Eqs. 16, 17
    and 21 give ``GM_ba, GK_ba, GB_ba`` per variation).  All variations
    share one grid; the Eq. 14 eigenvalues of every variation at every grid
    point come from stacked :func:`numpy.linalg.eigvals` calls, branches are
    tracked from quadratic predictions with the unclear steps split (all of
    them together), and the crossings that decide the result (the lowest
    flutter and divergence candidates of each variation, and any crossing
    whose kind, reduced-frequency validity or range membership is not
    settled by its bracket) are located by vectorized safeguarded Newton
    iterations with single-root continuation to ``|dq| / q <= q_rtol``.  The
    other crossings are only counted.  Per variation the answer is the one
    :func:`flutter_search` gives for that structure.

    Parameters
    ----------
    GM, GB, GK : array_like, shape (N_var, n, n) or (n, n)
        Generalized mass, damping and stiffness of each variation (leading
        axes are broadcast against each other and flattened).
    A0, A1, A2, D, E, R, b :
        Shared Eq. 13 approximation and semichord, as in
        :func:`app.numerics.statespace.aeroelastic_state_matrix`.
    q_range, V_range, condition, V, rho :
        As in :func:`flutter_search`.
    k_range : (float, float), optional
        Reduced-frequency range of the tabulated aerodynamics; flutter
        crossings outside it are not reported (as :attr:`Crossing.valid`).
    n_points : int, optional
        Shared initial grid (default 12; unclear steps are split per
        variation).  Cost grows linearly with it.
    q_rtol : float, optional
        Relative tolerance on the crossing dynamic pressures.
    workers : int, optional
        Threads sharing the variations (default: the CPU count, at most 4;
        fewer for small batches).  The answer does not depend on it.

    Returns
    -------
    FlutterSweepResult

    Raises
    ------
    ValueError
        On invalid arguments.

    Examples
    --------
    >>> import numpy as np
    >>> GK = np.stack([np.diag([1.0, 4.0]), np.diag([1.0, 6.25])])   # two variations
    >>> A0 = np.array([[0.0, 1.0], [-1.0, 0.0]])
    >>> z = np.zeros((2, 2))
    >>> res = flutter_sweep(np.eye(2), 0.02 * np.eye(2), GK, A0, z, z, np.zeros((2, 0)),
    ...                     np.zeros((0, 2)), np.zeros(0), 1.0, (0.0, 5.0), V=1.0)
    >>> np.round(res.q_F, 4)      # sqrt(0.02^2 (w1^2 + w2^2) / 2 + ((w2^2 - w1^2) / 2)^2)
    array([1.5003, 2.6253])
    """
    bt = _sweep_inputs(GM, GB, GK, A0, A1, A2, D, E, R, b, condition, V, rho)
    q_lo, q_hi = _q_bounds(bt, q_range, V_range)
    _check_counts(n_points, None, q_rtol)
    return _sweep_parallel(bt, q_lo, q_hi, _k_range(k_range), int(n_points), float(q_rtol), workers)


def _k_range(k_range):
    if k_range is None:
        return None
    try:
        k_range = tuple(float(x) for x in k_range)
    except (TypeError, ValueError) as exc:
        raise ValueError("k_range: must be a (k_min, k_max) pair") from exc
    if len(k_range) != 2 or not (0.0 <= k_range[0] < k_range[1]) or not np.isfinite(k_range[1]):
        raise ValueError(f"k_range: must be (k_min, k_max) with 0 <= k_min < k_max, got {k_range}")
    return k_range


#: Fewest variations per thread of a parallel sweep (below, thread start-up dominates).
_MIN_PER_THREAD = 64
#: Most variations tracked at once (their roots on the grid are held in memory).
_MAX_PER_PART = 2048


def _sweep_parallel(bt, q_lo, q_hi, k_range, n_points, q_rtol, workers):
    """:func:`_sweep_core` on contiguous parts of the variations in threads, results concatenated.

    Stacked LAPACK calls release the GIL, so the parts run on separate cores;
    every variation's answer is independent of the split.
    """
    nv = bt.GM.shape[0]
    if workers is None:
        workers = min(os.cpu_count() or 1, 4)
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers: must be a positive integer, got {workers}")
    threads = max(1, min(int(workers), nv // _MIN_PER_THREAD))
    # A few parts per thread even out the cost differences between variations; parts of at
    # most _MAX_PER_PART variations bound the memory of the tracked roots.
    parts = max(threads, min(4 * threads, nv // _MIN_PER_THREAD), -(-nv // _MAX_PER_PART))
    if parts == 1:
        return _sweep_core(bt, q_lo, q_hi, k_range, n_points, q_rtol)
    edges = np.linspace(0, nv, parts + 1).astype(int)
    subs = [bt.subset(slice(a, b)) for a, b in zip(edges[:-1], edges[1:])]
    with ThreadPoolExecutor(threads) as ex:
        res = list(ex.map(lambda sub: _sweep_core(sub, q_lo, q_hi, k_range, n_points, q_rtol), subs))
    cat = {f: np.concatenate([getattr(r, f) for r in res]) for f in
           ("q_F", "V_F", "omega_F", "freq_hz_F", "k_F", "mode", "q_D", "V_D", "mode_D", "n_crossings",
            "unresolved_steps")}
    return FlutterSweepResult(**cat, q=res[0].q, q_rtol=q_rtol)


def _sweep_core(bt, q_lo: float, q_hi: float, k_range, n_points: int, q_rtol: float) -> FlutterSweepResult:
    """Body of :func:`flutter_sweep` on a validated batch (see there); ``bt`` provides the stacked matrices."""
    nv, n, N = bt.GM.shape[0], bt.n, bt.N

    # Grid and reference point exactly as the single-case search.
    q_ref = 0.0 if bt.rho is None else 1e-8 * q_hi
    grid = _default_grid(bt, q_ref, q_hi, int(n_points))
    if q_lo > grid[0] and not np.any(np.isclose(grid, q_lo, rtol=0, atol=1e-12 * q_hi)):
        grid = np.sort(np.append(grid, q_lo))
    W0 = bt.identify(float(grid[0]))
    roots, unresolved = _track_batch(bt, grid, W0)

    # Events: a branch enters or leaves Re > floor between grid points.
    fl = 1e-9 * np.maximum(np.abs(roots).max(axis=2), 1e-300)  # (N_var, n_q)
    U = roots.real > fl[:, :, None]
    ev_v, ev_i, ev_j = np.nonzero(U[:, 1:] != U[:, :-1])
    la, lb = roots[ev_v, ev_i, ev_j], roots[ev_v, ev_i + 1, ev_j]
    qa, qb = grid[ev_i], grid[ev_i + 1]
    keep = ~((la.imag < 0) & (lb.imag < 0)) & (qb > q_lo) & (qa < q_hi)
    ev_v, ev_i, ev_j, la, lb, qa, qb = (x[keep] for x in (ev_v, ev_i, ev_j, la, lb, qa, qb))
    ne = ev_v.size
    up = U[ev_v, ev_i + 1, ev_j]
    # The stable end on the axis (to round-off): the branch leaves or regains Re = 0.
    stable_end = np.where(up, la.real, lb.real)
    axis = np.abs(stable_end) <= fl[ev_v, np.where(up, ev_i, ev_i + 1)]
    floor = fl[ev_v, ev_i]
    scale = np.abs(roots[ev_v, ev_i]).max(axis=1)

    def div_of(lam, e=slice(None)):
        return (lam.imag == 0.0) | (np.abs(lam) <= 1e-5 * np.maximum(scale[e], 1e-300))

    def k_of(lam, q):
        Vq = bt.V(q)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(Vq > 0, np.abs(lam.imag) * bt.b / Vq, np.inf)

    def valid_of(lam, q, div):
        ok = (q >= q_lo) & (q <= q_hi) & ~((lam.imag < 0) & ~div)
        if k_range is not None:
            kc = k_of(lam, q)
            ok &= div | ((kc >= k_range[0] - 1e-12) & (kc <= k_range[1] + 1e-12))
        return ok

    # What the bracket ends settle without locating the crossing.
    div_a, div_b = div_of(la), div_of(lb)
    near0 = (np.abs(la) <= 1e-3 * scale) | (np.abs(lb) <= 1e-3 * scale)
    settled = (div_a == div_b) & ~near0 & ~axis & (qa >= q_lo) & (qb <= q_hi)
    settled &= ~(div_a & ((la.imag != 0.0) | (lb.imag != 0.0)))
    valid_a = valid_of(la, np.clip(qa, q_lo, q_hi), div_a)
    valid_b = valid_of(lb, np.clip(qb, q_lo, q_hi), div_b)
    if k_range is not None:
        ka, kb = k_of(la, qa), k_of(lb, qb)
        margin = 0.05 * (k_range[1] - k_range[0])
        for lim in k_range:
            far = np.minimum(np.abs(ka - lim), np.abs(kb - lim)) > margin
            settled &= div_a | (far & ((ka - lim) * (kb - lim) > 0))
    settled &= valid_a == valid_b

    qc = np.full(ne, np.nan)
    lam = np.zeros(ne, complex)
    located = np.zeros(ne, bool)
    is_div = div_a.copy()
    is_valid = valid_a.copy()

    def locate(sel):
        e = np.flatnonzero(sel & ~located)
        if e.size == 0:
            return
        sgn, axs = e[~axis[e]], e[axis[e]]
        if sgn.size:
            def mats_d(idx, q):
                return bt.pairs_d(ev_v[sgn[idx]], q)
            qc[sgn], lam[sgn], _, _ = _newton(mats_d, qa[sgn], qb[sgn], la[sgn], lb[sgn], q_rtol)
        if axs.size:
            def mats(idx, q):
                return bt.pairs(ev_v[axs[idx]], q)
            qc[axs], lam[axs], _ = _refine(mats, N, qa[axs], qb[axs], la[axs], lb[axs], np.ones(axs.size, bool),
                                           floor[axs], q_rtol)
        located[e] = True
        is_div[e] = div_of(lam[e], e)
        is_valid[e] = valid_of(lam[e], qc[e], is_div[e])

    locate(~settled)

    def lowest(want_div):
        """Per variation, the located valid destabilizing event of the wanted kind with the lowest q (-1 if none)."""
        while True:
            cand = up & is_valid & (is_div == want_div)
            sure = cand & located
            ub = np.full(nv, np.inf)
            np.minimum.at(ub, ev_v[sure], qc[sure])
            unl = cand & ~located
            np.minimum.at(ub, ev_v[unl], qb[unl])
            need = unl & (qa < ub[ev_v])
            if not need.any():
                break
            locate(need)
        out = np.full(nv, -1)
        e = np.flatnonzero(up & is_valid & (is_div == want_div) & located)
        if e.size:
            e = e[np.lexsort((qc[e], ev_v[e]))]
            first = np.r_[True, ev_v[e][1:] != ev_v[e][:-1]]
            out[ev_v[e][first]] = e[first]
        return out

    f = lowest(False)
    d = lowest(True)
    n_cross = np.bincount(ev_v[is_valid], minlength=nv)
    mode_col = np.where(ev_j < 2 * n, ev_j // 2 + 1, -1)
    Vc = bt.V(np.nan_to_num(qc))
    omega = np.where(is_div, 0.0, np.abs(lam.imag))
    with np.errstate(divide="ignore", invalid="ignore"):
        kc = np.where(Vc > 0, omega * bt.b / Vc, np.inf)
    has_f, has_d = f >= 0, d >= 0
    nan = np.full(nv, np.nan)
    q_F, V_F, w_F, k_F = nan.copy(), nan.copy(), nan.copy(), nan.copy()
    q_F[has_f], V_F[has_f], w_F[has_f], k_F[has_f] = qc[f[has_f]], Vc[f[has_f]], omega[f[has_f]], kc[f[has_f]]
    q_D, V_D = nan.copy(), nan.copy()
    q_D[has_d], V_D[has_d] = qc[d[has_d]], Vc[d[has_d]]
    mode_F = np.full(nv, -1)
    mode_F[has_f] = mode_col[f[has_f]]
    mode_D = np.full(nv, -1)
    mode_D[has_d] = mode_col[d[has_d]]
    return FlutterSweepResult(q_F=q_F, V_F=V_F, omega_F=w_F, freq_hz_F=w_F / (2 * np.pi), k_F=k_F, mode=mode_F,
                              q_D=q_D, V_D=V_D, mode_D=mode_D, n_crossings=n_cross,
                              unresolved_steps=unresolved, q=grid, q_rtol=q_rtol)
