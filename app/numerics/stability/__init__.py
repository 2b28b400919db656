"""Root loci and stability boundaries of the Eq. 14 state-space model, and the p-k method.

"A root locus analysis of the system matrix of Eq. (14) with variable
dynamic pressure yields the open-loop flutter q_F at which a branch crosses
to the right side of the Laplace domain at s = i omega_F" (Karpel &
Wieseman 1994).  This package

* solves the eigenvalues of Eq. 14 on a stack of dynamic pressures (one
  batched :func:`numpy.linalg.eigvals`; no eigenvectors of the full
  system are needed for tracking; :mod:`.stacks`, along the flight-condition
  law of :mod:`.path`),
* follows every root along the sweep (root-locus branch tracking,
  :mod:`.tracking` and :mod:`.matching`): each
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
* names each branch by its ``q = 0`` root (:mod:`.branches`): structural
  branches by mode number (ascending undamped natural frequency of
  ``GK, GM``, Eq. 23), aerodynamic lag branches by their lag root
  ``(V/b) R_j``,
* locates every crossing of the imaginary axis on the tracked branch's real
  part by safeguarded Newton iterations with the exact eigenvalue
  derivative (left/right eigenvectors and ``dA/dq`` of Eq. 14), all
  crossings at once, the branch continued by shifted inverse /
  Rayleigh-quotient iteration on the single root: flutter (complex pair),
  divergence (a real root through ``s = 0``), in both directions; the
  derivative at the crossing is the reported slope (:mod:`.crossing`;
  the single-case entry points are in :mod:`.search`),
* sweeps many structural variations (Eqs. 16, 17, 21) sharing one Eq. 13
  aerodynamic model at once (:func:`flutter_sweep`, :mod:`.sweep`): stacked
  eigenvalues, tracking vectorized over the variations, and only the
  crossings that decide each variation's answer located (the others are
  counted from their brackets).

The frequency-domain reference is the p-k method on tabulated aerodynamic
forces (:mod:`.pk` for the roots, :mod:`.pk_search` for its crossings).  The
records (:mod:`.results`) are shared: a :class:`Crossing` comes from either method.
"""

from .pk import PKLocus, pk_locus
from .pk_search import pk_flutter
from .results import BranchInfo, Crossing, FlutterResult, FlutterSweepResult, RootLocus, StartRoot
from .search import find_crossings, flutter_search, root_locus
from .sweep import flutter_sweep

__all__ = [
    "BranchInfo",
    "Crossing",
    "FlutterResult",
    "FlutterSweepResult",
    "PKLocus",
    "RootLocus",
    "StartRoot",
    "find_crossings",
    "flutter_search",
    "flutter_sweep",
    "pk_flutter",
    "pk_locus",
    "root_locus",
]
