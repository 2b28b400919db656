"""Root-locus branch tracking of Eq. 14 along a dynamic-pressure grid, one system or a batch.

Steps matched from predictions (:mod:`.matching`), unclear steps split; stationary roots left out
of the matching; the single-case :class:`~.results.RootLocus` and the batched branch roots.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .matching import (
    _COINCIDENT,
    _assign,
    _deep_stable,
    _extrapolate,
    _resolve_pairs,
    _spacing,
    _step_match,
    _unclear,
)
from .path import _search_grid
from .results import RootLocus

if TYPE_CHECKING:
    from .stacks import _Batch, _Sweep

#: Splitting depth limit for unclear steps of the batched sweep.
_SWEEP_DEPTH = 3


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


def _real_roots(W: np.ndarray):
    """Per point of ``W`` (n, N): its real roots, their number and order along the axis, and its
    coincidence tolerance (what the seeds take from :func:`~.matching._step_match`'s rules)."""
    tol = _COINCIDENT * np.maximum(np.abs(W).max(axis=1), 1e-300)
    real = np.abs(W.imag) <= tol[:, None]
    return real, real.sum(axis=1), np.argsort(np.where(real, W.real, np.inf), axis=1, kind="stable"), tol


class _Deflated:
    """A sweep whose eigenvalues leave out the stationary roots ``drop`` (see :func:`_stationary`)."""

    def __init__(self, sweep, drop: np.ndarray):
        self._sweep, self._drop = sweep, drop

    def __getattr__(self, name):
        return getattr(self._sweep, name)

    def eigvals(self, q):
        w = self._sweep.eigvals(q)
        return _without(w, np.broadcast_to(self._drop, w.shape[:-1] + self._drop.shape))


class _Track:
    """Points and step assignments of one tracked sweep (single structural case).

    Steps are matched from predictions (quadratic extrapolation of each
    branch over the previous points), all steps of a pass at once; a step
    whose assignment is unclear is split, all such steps of a level at once
    (one stacked eigenvalue call).  With ``origin`` (matched conditions) a
    virtual first point at ``q = V = 0`` carries the lag roots at 0, so
    the first step predicts them proportional to ``V``.  With ``exact=False``
    a step whose doubt lies only among roots far in the stable half-plane is
    settled without splitting (:func:`~.matching._deep_stable`); ``loose``
    labels, per step, the groups of roots among which it leaves the branch
    identities uncertain (0: certain).  With ``names`` (a code per branch,
    in the column order of ``W[0]``) only such groups of one name are settled,
    so no name is guessed; with neither, only doubt among roots that coincide
    at a step's start is.
    """

    def __init__(self, sweep, q, W, origin=None, exact=True, names=None):
        self.sweep = sweep
        self.exact = exact
        self.names = None if names is None else np.asarray(names)
        self.k0 = 0 if origin is None else 1
        if origin is not None:
            q = np.concatenate([[0.0], q])
            W = np.concatenate([origin[None], W])
        self.q = q
        self.t = sweep.t(q)
        self.W = W
        self.sep, self.rep = _spacing(W)
        self.real, self.n_real, self.by_real, self.tol = _real_roots(W)
        ns, N = W.shape[0] - 1, W.shape[1]
        self.P = np.tile(np.arange(N), (ns, 1))
        self.Pinv = self.P.copy()
        self.pred = W[:-1].copy()
        self.ratio = np.zeros(ns)
        self.step = np.zeros(ns)
        self.sign = np.zeros(ns, bool)
        self.perm = np.zeros(ns, bool)
        self.fixed = np.zeros(ns, bool)
        self.loose = np.zeros((ns, N), int)
        # Linear predictions along the seeded branches seed the history of the first pass (every
        # step is then computed from predictions; a wrong seed only costs a further pass, and
        # seeds by nearest neighbour alone make changes travel one step per pass).
        self._seed(np.arange(ns))
        if origin is not None:
            self.P[0], self.Pinv[0] = np.arange(N), np.arange(N)
            self.perm[0] = self.fixed[0] = True

    def _seed(self, steps):
        """Seed ``steps`` in turn: each root of ``W[i]`` goes to the root of ``W[i + 1]`` nearest its
        linear prediction along the seeded branch (constant at the first step), real roots in their
        order along the axis where that is certain, as the passes match them
        (:func:`~.matching._order_real`: a seed the first pass changes costs a pass over the next
        two steps).  Not past a stationary root: the passes decide there."""
        W, t = self.W, self.t
        for i in np.unique(steps):
            wa, wb = W[i], W[i + 1]
            pred = wa
            dt = float(t[i] - t[i - 1]) if i else 0.0
            if dt != 0.0:  # (eigenvalues are finite, so is the prediction)
                back = W[i - 1][self.Pinv[i - 1]]  # the branch of each root of W[i], one point back
                pred = wa + (wa - back) * (float(t[i + 1] - t[i]) / dt)
            p0 = np.abs(pred[:, None] - wb[None, :]).argmin(axis=1)
            if np.bincount(p0, minlength=p0.size).max() > 1:
                p0 = _assign(wb, pred)
            n = self.n_real[i]
            if n and n == self.n_real[i + 1] and not np.any(self.real[i + 1][p0] > self.real[i]) \
                    and not np.any(np.abs(wb[p0] - wa) <= self.tol[i]):
                p0[self.by_real[i][:n]] = self.by_real[i + 1][:n]
            self.P[i], self.Pinv[i] = p0, np.argsort(p0)
            self.perm[i] = True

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
            pe, ok = _resolve_pairs(Y[e], T[e], nh[e], W[i[e] + 1], self.t[i[e] + 1], p[e], *(x[e] for x in det[:3]))
            e, pe = e[ok], pe[ok]
            p[e], ratio[e], step[e], perm[e] = pe, 0.0, 0.0, True
        self.loose[i] = 0
        u = np.flatnonzero(_unclear(ratio, step, sign, perm) & (nh >= 2))
        if u.size:
            ok, pu, doubt = _deep_stable(W[i[u]], W[i[u] + 1], pred[u], p[u], sign[u], det[3][u], det[1][u],
                                         names=self._row_names(i[u]), far=not self.exact)
            u = u[ok]
            p[u], ratio[u], step[u], perm[u] = pu[ok], 0.0, 0.0, True
            self.loose[i[u]] = doubt[ok]
        # A new choice within a settled far-stable group does not propagate: whichever it is, the
        # group's roots stay far-stable, and a mix of names is caught at the end (_mixed_names).
        changed = np.any((p != P[i]) & (self.loose[i] == 0), axis=1) | (perm != self.perm[i])
        P[i], self.pred[i] = p, pred
        Pinv[i] = np.argsort(p, axis=1)
        self.ratio[i], self.step[i], self.sign[i], self.perm[i] = ratio, step, sign, perm
        return changed

    def _row_names(self, steps):
        """Name codes of the roots at the points ``steps`` (E, N), through the current assignments; None
        without names."""
        if self.names is None:
            return None
        ridx = _columns(self.P[:int(steps.max())], self.P.shape[1])[steps]
        out = np.empty(ridx.shape, dtype=self.names.dtype)
        np.put_along_axis(out, ridx, np.broadcast_to(self.names, ridx.shape), axis=1)
        return out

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
        for name, arr in zip(("real", "n_real", "by_real", "tol"), _real_roots(Wm)):
            setattr(self, name, np.insert(getattr(self, name), pos, arr, axis=0))
        for name in ("P", "Pinv", "pred", "ratio", "step", "sign", "perm", "fixed", "loose"):
            arr = getattr(self, name)
            setattr(self, name, np.insert(arr, pos, arr[steps], axis=0))
        first = steps + np.arange(steps.size)
        # Both halves are seeded like the first pass (their recomputation then starts from histories
        # through the midpoints).
        self._seed(np.concatenate([first, first + 1]))
        return np.concatenate([first, first + 1, first + 2, first + 3])


def _track(sweep: "_Sweep", q_grid: np.ndarray, W: np.ndarray, max_points: int, origin=None, exact=True,
           names=None):
    """Match the roots along ``q_grid`` (eigenvalues ``W``), splitting unclear steps.

    Returns ``q, W, P, n_bad, loose`` without the virtual origin: ``P[i]``
    maps the roots at ``q[i]`` to those at ``q[i + 1]``; ``n_bad`` counts
    steps still unclear at the refinement limit (assigned optimally on the
    prediction distance); ``loose[i]`` labels the groups of roots at ``q[i]``
    whose assignment was settled as far-stable (``exact=False``, see :class:`_Track`).
    """
    tr = _Track(sweep, q_grid, W, origin, exact, names)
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
    return tr.q[k0:], tr.W[k0:], tr.P[k0:], int(bad.size), tr.loose[k0:]


def _locus(sweep: "_Sweep", q_lo: float, q_hi: float, n_points: int, max_points: int, exact: bool = True,
           seed_grid=None, named: bool = False):
    """Tracked locus from the reference point to ``q_hi`` plus the raw eigenvalues and branch columns.

    ``exact=False`` (a crossing search): doubt among roots far in the stable half-plane is settled
    without splitting (:class:`_Track`).  Every crossing is found either way; where a branch whose
    identity such a step left uncertain reaches the axis (its crossing is named after it), the
    locus is tracked again from the points already solved, settling such doubt only among branches
    of one name, and with every step resolved if names still mix (not for a real root reaching it
    from among lag roots only: which lag root a divergence left carries no meaning).  Doubt among roots that coincide at a
    step's start is settled in every tracking (:func:`~.matching._deep_stable`).

    ``seed_grid`` (see :func:`_seeded_grid`) adds points to the initial grid.  ``named`` (with
    ``exact``): the first tracking settles far-stable doubt among branches of one name already (the
    members of a structural pair count as two names).
    """
    grid = _seeded_grid(_search_grid(sweep, q_lo, q_hi, n_points), seed_grid, max_points)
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
    W_grid = W
    if keep.size == 0:
        # No root moves with q (no aerodynamic coupling): every branch keeps its value at the reference point.
        q, W, ridx, n_bad = grid, W_grid, np.zeros((grid.size, 0), int), 0
    else:
        if exact and named:
            q, W, P, n_bad = _named_track(sweep, grid, W_grid, max_points, origin, infos, order, keep, True)
        else:
            q, W, P, n_bad, loose = _track(sweep, grid, W_grid, max_points, origin, exact)
            if not exact and loose.any() and _mixed_names(W, _columns(P, keep.size), loose, infos, order, keep):
                # Again from the points already solved, settling far-stable doubt only among branches of
                # one name (Roger's repeated lag roots, an actuator's roots): no name is then a guess.
                q, W, P, n_bad = _named_track(sweep, q, W, max_points, origin, infos, order, keep, False)
        ridx = _columns(P, keep.size)
    pos = np.full(N, -1)
    pos[keep] = np.arange(keep.size)
    roots = np.empty((q.size, N), complex)
    for j, c in enumerate(order):
        roots[:, j] = W[np.arange(q.size), ridx[:, pos[c]]] if pos[c] >= 0 else infos[j].root0
    locus = RootLocus(q=q, V=sweep.V(q), roots=roots, branches=tuple(infos), b=sweep.system.b,
                      rho=sweep.rho, unresolved_steps=n_bad)
    return locus, roots, np.broadcast_to(np.arange(N), roots.shape)


def _named_track(sweep, q, W, max_points, origin, infos, order, keep, members):  # noqa: ANN001, ANN202
    """:func:`_track` settling far-stable doubt only among branches of one name (:func:`_name_codes`), and
    with every step resolved if names moved by a later pass still mix; ``q, W, P, n_bad``."""
    q, W, P, n_bad, loose = _track(sweep, q, W, max_points, origin, False, _name_codes(infos, order, keep, members))
    if loose.any() and _mixed_names(W, _columns(P, keep.size), loose, infos, order, keep):
        q, W, P, n_bad, _ = _track(sweep, q, W, max_points, origin, True)
    return q, W, P, n_bad


def _seeded_grid(grid: np.ndarray, seed, max_points: int) -> np.ndarray:
    """The initial grid with the points of ``seed`` strictly inside it added (near-duplicates dropped).

    A seed is a related case's refined grid, e.g. the basic case's tracked
    locus of the same flight: the steps it had to split are split from the
    start, so a variation spends no refinement rounds finding them again.
    Every point of ``grid`` is kept, so the search is at least as fine as
    without a seed, and its refinement still splits wherever this case's own
    steps are unclear.  A seed that would take the grid past ``max_points``,
    or holds non-finite values, is not used.
    """
    if seed is None:
        return grid
    seed = np.asarray(seed, dtype=float).ravel()
    if not np.all(np.isfinite(seed)):
        return grid
    tol = 1e-9 * (grid[-1] - grid[0])
    inner = np.unique(seed[(seed > grid[0] + tol) & (seed < grid[-1] - tol)])
    if inner.size:
        inner = inner[np.concatenate([[True], np.diff(inner) > tol])]
        near = np.abs(inner[:, None] - grid[None, :]).min(axis=1) <= tol
        inner = inner[~near]
    merged = np.union1d(grid, inner)
    return grid if merged.size > max_points else merged


#: Relative difference below which two branches' ``q = 0`` frequencies are one (repeated roots).
_SAME_OMEGA0 = 1e-6


def _names(infos, order, keep, members: bool = False) -> list:
    """The name (kind, mode, ``q = 0`` frequency) of the branch in each kept column of the first point;
    ``members``: with the member (upper or lower) of a structural pair too.

    Frequencies within ``_SAME_OMEGA0`` of each other (in a chain, per kind and mode) are one: a
    root repeated once per mode (Roger's lag roots) comes out of the eigensolver with round-off
    differences, which may fall on either side of any fixed rounding.
    """
    pos = np.full(len(order), -1)
    pos[keep] = np.arange(keep.size)
    raw = [None] * keep.size
    for j, c in enumerate(order):
        if pos[c] >= 0:
            br = infos[j]
            member = (bool(br.upper),) if members and br.kind == "structural" else ()
            raw[pos[c]] = (br.kind, br.mode, float(br.omega0)) + member
    name = list(raw)
    by_omega = sorted(range(len(raw)), key=lambda i: (str(raw[i][0]), str(raw[i][1]), raw[i][3:], raw[i][2]))
    for a, b in zip(by_omega, by_omega[1:]):
        ra, rb = raw[a], raw[b]
        if ra[:2] == rb[:2] and ra[3:] == rb[3:] and abs(rb[2] - ra[2]) <= _SAME_OMEGA0 * max(abs(ra[2]), abs(rb[2])):
            name[b] = name[a]
    return name


def _name_codes(infos, order, keep, members: bool = False) -> np.ndarray:
    """An integer code per kept column of the first point, equal for branches of one name (:func:`_names`;
    ``members``: the two members of a structural pair apart, a drawn locus keeping each on its own path)."""
    index: dict = {}
    return np.array([index.setdefault(n, len(index)) for n in _names(infos, order, keep, members)], dtype=int)


def _mixed_names(W, ridx, loose, infos, order, keep) -> bool:
    """Whether a tracked branch that reaches the axis passed a far-stable group (``loose``, see
    :func:`_track`) holding a branch of another name (kind, mode, ``q = 0`` frequency): its
    crossing would then be named after a guess.  Repeated roots (Roger's lag roots, one per mode)
    share a name, so settling among them is no guess; nor is settling among lag roots of other
    values for a real root that reaches the axis (a divergence), whose lag root of origin is
    arbitrary (the service names a divergence after the mode of its null vector)."""
    name = _names(infos, order, keep)
    lab = np.take_along_axis(loose, ridx[:-1], axis=1)  # group of each branch at each step
    fl = 1e-9 * np.maximum(np.abs(W).max(axis=1), 1e-300)
    cols = np.take_along_axis(W, ridx, axis=1)
    at_axis = cols.real >= -fl[:, None]
    near = np.any(at_axis, axis=0)
    # A real root reaching the axis among lag roots only is a divergence on "a lag root": which of
    # them carries no meaning (answers name a divergence after its structural null vector).
    real_lag = np.all(np.where(at_axis, cols.imag == 0.0, True), axis=0)
    for c in np.flatnonzero(near & np.any(lab > 0, axis=0)):
        for i in np.flatnonzero(lab[:, c]):
            group = [name[k] for k in np.flatnonzero(lab[i] == lab[i, c])]
            if real_lag[c] and all(g[0] == "lag" for g in group):
                continue
            if any(g != name[c] for g in group):
                return True
    return False


def _columns(P: np.ndarray, N: int) -> np.ndarray:
    """Column of each branch at every point, shape (n_q, N), from the step assignments ``P`` (n_q - 1, N)."""
    ridx = np.empty((P.shape[0] + 1, N), dtype=int)
    ridx[0] = np.arange(N)
    for i in range(P.shape[0]):
        ridx[i + 1] = P[i][ridx[i]]
    return ridx


def _chain(bt: _Batch, var, H, T, nh, qa, qb, wb, depth, dq_min, drop=None, names=None):
    """Assignment of the tracked branches (history ``H`` at ``T``, newest at ``qa``) to the raw roots ``wb`` at ``qb``.

    ``H`` (E, 3, N) holds the branch roots at up to three previous points
    (``nh`` of them valid, newest last), ``T`` their grid variable.  Each
    branch is predicted at ``qb`` (:func:`_extrapolate`) and matched by
    :func:`_step_match`; unclear steps are split (eigenvalues only, all
    pairs at once) down to a depth limit.  Returns ``p`` (E, N), branch
    ``j`` being root ``wb[p[j]]``, and an ``unresolved`` flag per pair.
    ``drop`` (E, k) are stationary roots left out of the tracking (see
    :func:`_stationary`); the midpoint eigenvalues lose them too.  ``names``
    (E, N) codes the branches' names (:func:`_branch_names`): doubt within
    one name far in the stable half-plane is settled without splitting
    (:func:`~.matching._deep_stable`).
    """
    wa = H[:, 2]
    pred = _extrapolate(T, H, nh, bt.t(qb))
    (sep_a, rep_a), (sep_b, rep_b) = _spacing(wa), _spacing(wb)
    p, ratio, step, sign, perm, det = _step_match(wa, wb, pred, sep_a, sep_b, rep_a, rep_b)
    unclear = _unclear(ratio, step, sign, perm)
    tb = bt.t(qb)
    e = np.flatnonzero(unclear)
    if e.size:
        pe, ok = _resolve_pairs(H[e], T[e], nh[e], wb[e], tb[e], p[e], *(x[e] for x in det[:3]))
        e, pe = e[ok], pe[ok]
        p[e], unclear[e], perm[e] = pe, False, True
    e = np.flatnonzero(unclear)
    if e.size and names is not None:
        ok, pe, _ = _deep_stable(wa[e], wb[e], pred[e], p[e], sign[e], det[3][e], det[1][e], names[e])
        e = e[ok]
        p[e], unclear[e], perm[e] = pe[ok], False, True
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
        nm = None if names is None else names[split]
        p1, u1 = _chain(bt, sv, Hs, Ts, ns, qa[split], qm, wm, depth + 1, dq_min, ds, nm)
        wm_b = np.take_along_axis(wm, p1, axis=1)
        H2 = np.concatenate([Hs[:, 1:], wm_b[:, None]], axis=1)
        T2 = np.concatenate([Ts[:, 1:], bt.t(qm)[:, None]], axis=1)
        p2, u2 = _chain(bt, sv, H2, T2, np.minimum(ns + 1, 3), qm, qb[split], wb[split], depth + 1, dq_min, ds, nm)
        p[split] = p2
        unresolved[split] = u1 | u2
        perm[split] = True
    for e in np.flatnonzero(~perm):
        p[e] = _assign(wb[e], pred[e])
    return p, unresolved


def _branch_names(bt: _Batch, N: int) -> np.ndarray:
    """A code per branch column of a batch (:func:`~.branches._identify_batch` order): structural
    roots and any further poles their own column, lag roots the first column of their value
    (Roger's lag roots repeat once per mode and share a name)."""
    code = np.arange(N)
    n2, R = 2 * bt.n, np.asarray(bt.R)
    if R.size:
        _, first, inv = np.unique(R, return_index=True, return_inverse=True)
        code[n2:n2 + R.size] = n2 + first[inv.reshape(-1)]
    return code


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
        if Nt == 0:
            continue  # no root moves with q (no aerodynamic coupling): all keep their values
        names = np.broadcast_to(_branch_names(bt, N), (ne, N))
        if keep is not None:
            names = np.take_along_axis(names, keep, axis=1)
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
                          0, dq_min, drop, names)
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
