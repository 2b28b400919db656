"""Stability search of one Eq. 14 system with variable ``q``: root locus, crossings, flutter.

The single-case entry points: tracked locus (:mod:`.tracking`), every crossing located
(:mod:`.crossing`), flutter and divergence with the crossings outside ``k_range`` set apart.
"""

from __future__ import annotations

from ..statespace import AeroelasticSystem
from .crossing import _crossings_on_locus, _start_roots
from .path import _check_counts, _q_bounds
from .results import Crossing, FlutterResult, RootLocus
from .stacks import _sweep_from_args
from .tracking import _locus

__all__ = ["find_crossings", "flutter_search", "root_locus"]

#: Default initial grid of the single-case search.  Steps are split where the matching is unclear,
#: in particular where a root moves by more than its distance to the nearest other root.  That is
#: what a crossing hidden between grid points needs: a branch's curvature obeys the second-order
#: perturbation bound ``|lambda''| <~ 2 |dA/dq|^2 / gap`` (gap to the nearest other root), so a
#: hump narrower than a step comes with a close approach of two roots (a veering or coalescence),
#: and the grid sets the cost, not the resolution of the crossings.
_N_POINTS = 13
#: Default initial grid of a root locus that is returned or drawn: its branches are the answer,
#: so they keep the finer grid (crossings are located to ``q_rtol`` either way).
_N_POINTS_LOCUS = 25
#: Default refinement cap of a single-case search (grid points after splitting).
_MAX_POINTS = 500


def _single_case(system, q_range, V_range, condition, V, rho, n_points, max_points, q_rtol):
    """Validated arguments of a single-case search: ``sweep, q_lo, q_hi`` and the grid cap
    (default ``max(20 n_points, _MAX_POINTS)``)."""
    sweep = _sweep_from_args(system, condition, V, rho)
    q_lo, q_hi = _q_bounds(sweep, q_range, V_range)
    max_points = max(20 * int(n_points), _MAX_POINTS) if max_points is None else max_points
    _check_counts(n_points, max_points, q_rtol)
    return sweep, q_lo, q_hi, int(max_points)


def root_locus(system: AeroelasticSystem, q_range=None, *, V_range=None, condition: str = "nonmatched",
               V=None, rho=None, n_points: int = _N_POINTS_LOCUS, max_points: int | None = None,
               resolve_lags: bool = True) -> RootLocus:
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
        25 here, 13 for the crossing searches); steps are refined where the assignment is ambiguous, so the grid
        only has to resolve the branches' shape, not the crossings.
    max_points : int, optional
        Cap on grid size after refinement (default ``max(20 n_points, 500)``).
    resolve_lags : bool, optional
        Resolve every step (default).  False: doubt among branches of one
        name far in the stable half-plane (Roger's lag roots, repeated once
        per mode) is settled without splitting, so which of them continues
        which carries no meaning; every other branch is tracked as with
        True (for a locus that does not show the lag branches).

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
    sweep, q_lo, q_hi, max_points = _single_case(system, q_range, V_range, condition, V, rho, n_points, max_points,
                                                 1e-6)
    return _locus(sweep, q_lo, q_hi, int(n_points), max_points, named=not resolve_lags)[0]


def find_crossings(system: AeroelasticSystem, q_range=None, *, V_range=None, condition: str = "nonmatched",
                   V=None, rho=None, n_points: int = _N_POINTS, max_points: int | None = None,
                   q_rtol: float = 1e-6, exact_branches: bool = False, seed_grid=None,
                   ) -> tuple[tuple[Crossing, ...], tuple[Crossing, ...], RootLocus]:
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
    exact_branches : bool, optional
        Resolve every step of the locus, as :func:`root_locus` does.  By
        default a step whose doubt lies only among roots far in the stable
        half-plane (real parts left of minus the largest displacement the
        doubt allows) is settled without splitting: the crossings and their
        branches are the same (a branch left uncertain that reaches the axis
        makes the locus tracked again, with such doubt settled only among
        branches of one name, or with every step resolved), except which lag root a
        divergence found on a lag branch left (``branch_omega0``), and the
        returned locus may swap the identities of heavily damped roots where
        they crowd.
    seed_grid : array_like, optional
        Dynamic pressures added to the initial grid, e.g. the refined grid
        (``root_locus.q``) of a related case in the same flight: steps that
        case had to split start split.  The grid keeps its own points, so the
        crossings are those of the unseeded search (each located to
        ``q_rtol``); a seed beyond ``max_points`` is ignored.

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
    valid, spurious, locus, _start = _search(system, q_range, V_range, condition, V, rho, n_points, max_points,
                                             q_rtol, exact_branches, seed_grid)
    return valid, spurious, locus


def _search(system, q_range, V_range, condition, V, rho, n_points, max_points, q_rtol, exact_branches, seed_grid):
    """:func:`find_crossings` and the roots unstable at the range's low end (:func:`~.crossing._start_roots`)."""
    sweep, q_lo, q_hi, max_points = _single_case(system, q_range, V_range, condition, V, rho, n_points, max_points,
                                                 q_rtol)
    locus, W, idx = _locus(sweep, q_lo, q_hi, int(n_points), max_points, exact=bool(exact_branches),
                           seed_grid=seed_grid)
    valid, spurious = _crossings_on_locus(sweep, locus, W, idx, q_lo, q_hi, float(q_rtol))
    return valid, spurious, locus, _start_roots(sweep, locus, W, q_lo)


def flutter_search(system: AeroelasticSystem, q_range=None, *, V_range=None, condition: str = "nonmatched",
                   V=None, rho=None, n_points: int = _N_POINTS, max_points: int | None = None,
                   q_rtol: float = 1e-6, exact_branches: bool = False, seed_grid=None) -> FlutterResult:
    """Open-loop flutter and divergence search on Eq. 14 with variable ``q``.

    The validated entry point of the state-space search: tracks the root locus,
    locates every crossing (flutter, divergence, both directions) and
    separates crossings outside the aerodynamic data's ``k_range``.

    Parameters
    ----------
    system, q_range, V_range, condition, V, rho, n_points, max_points, q_rtol, exact_branches, seed_grid :
        As in :func:`find_crossings`.

    Returns
    -------
    FlutterResult
        With ``unstable_at_start``: the roots already unstable at the
        range's low end, whose instability no crossing in the range shows.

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
    crossings, spurious, locus, start = _search(system, q_range, V_range, condition, V, rho, n_points, max_points,
                                                q_rtol, exact_branches, seed_grid)
    return FlutterResult(crossings=crossings, spurious=spurious, root_locus=locus, unstable_at_start=start)
