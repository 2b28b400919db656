"""Batched flutter sweeps continued along the sweep: tracked loci at anchors, Newton in between.

Neighbouring variations of a sweep have nearly the same root locus.  The full
tracked locus (:func:`~.sweep._sweep_core`) is computed only for anchor
variations (every ``_ANCHOR_STEP``-th along the sweep order and the last).
Two neighbouring anchors agree when they have the same crossings (branch,
direction, kind, validity) and branches unstable at the range's low end, the
same deciding flutter and divergence branches with sign-change crossings
whose ``q`` changes by less than ``_Q_JUMP`` and
stays apart from the next candidate of its kind, no flutter crossing near the
``k_range`` limits, and (the guard) every branch without a crossing keeps a
damping margin: its largest ``Re lambda / |lambda|`` at the grid points in
range is below ``-_MARGIN`` at both anchors and changes by less than
``_MARGIN_CHANGE`` of itself.  A branch close to the axis at an anchor may
cross it for the variations in between (a hump mode, or a crossing entering
the range), which the continuation of the deciding crossings would not see.

Intervals whose anchors do not agree are cut into ``_SPLIT`` parts, whose new
ends are tracked, level by level, down to neighbouring variations.  Between
agreeing anchors each deciding crossing is predicted by interpolation along
the sweep (arc length of the variations' matrices; quadratic through a third
tracked or located variation) and located by Newton steps on its branch
(:func:`_first_steps`, then the safeguarded bracketed iterations of
:func:`~.crossing._newton` where those do not converge), in levels so that
most predictions come from close neighbours.  A variation whose iteration
leaves its bracket, or whose root leaves the interpolated branch or changes
kind, direction or validity, is tracked.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .crossing import _continue_root, _derivative, _newton
from .results import FlutterSweepResult
from .sweep import _MAX_PER_PART, _MIN_PER_THREAD, _sweep_core, _sweep_parallel

#: Fewest variations continued along the sweep (smaller sweeps track every variation).
_MIN_CONTINUED = 24
#: Initial spacing of the anchors along the sweep order.
_ANCHOR_STEP = 32
#: Parts an interval is cut into when its anchors disagree.
_SPLIT = 4
#: Guard: a branch without a crossing at the anchors whose largest ``Re lambda / |lambda|``
#: (minus its damping ratio) in range is above ``-_MARGIN`` at either anchor splits the interval.
_MARGIN = 2e-3
#: Guard: the interval is split where a margin changes by more than this fraction of itself.
_MARGIN_CHANGE = 0.5
#: Largest relative change of a deciding crossing's ``q`` between two anchors that is continued.
_Q_JUMP = 0.2
#: Least relative distance from a deciding crossing to a further candidate of its kind (besides their change).
_Q_GAP = 0.02

_FIELDS = ("q_F", "V_F", "omega_F", "freq_hz_F", "k_F", "mode", "q_D", "V_D", "mode_D", "n_crossings",
           "unresolved_steps", "unstable_at_start")


def _sweep_continued(bt, q_lo, q_hi, k_range, n_points, q_rtol, workers, guard=True) -> FlutterSweepResult:
    """:func:`~.sweep.flutter_sweep` by continuation along the sweep (see the module docstring).

    ``guard=False`` turns the damping-margin guard off (for tests that show
    what it catches); every other agreement check stays.
    """
    nv = bt.GM.shape[0]
    workers = _workers(workers)
    if nv < _MIN_CONTINUED:
        return _sweep_parallel(bt, q_lo, q_hi, k_range, n_points, q_rtol, workers)
    order, s = _path(bt)
    sb = bt.subset(order)
    out = _Store(nv, sb.N)
    grid = None

    def track(idx):
        nonlocal grid
        idx = np.asarray(idx, int)
        if idx.size == 0:
            return
        for res, det, part in _tracked(sb, idx, q_lo, q_hi, k_range, n_points, q_rtol, workers):
            out.put(part, res, det)
            grid = res.q

    anchors = np.unique(np.r_[np.arange(0, nv, _ANCHOR_STEP), nv - 1])
    track(anchors)
    todo = [(int(a), int(b)) for a, b in zip(anchors[:-1], anchors[1:]) if b - a > 1]
    accepted = []
    while todo:
        split = []
        for a, b in todo:
            (split if out.disagree(a, b, guard) else accepted).append((a, b))
        # Each interval that cannot be continued is cut into _SPLIT parts (fewer levels of tracking).
        cuts = [np.unique(np.linspace(a, b, _SPLIT + 1).round().astype(int)) for a, b in split]
        track(np.concatenate([c[1:-1] for c in cuts] + [np.zeros(0, int)]))
        todo = [(int(x), int(y)) for c in cuts for x, y in zip(c[:-1], c[1:]) if y - x > 1]
    failed = _continue(sb, out, s, accepted, q_lo, q_hi, k_range, q_rtol, workers)
    if failed.size:
        res = _sweep_parallel(sb.subset(failed), q_lo, q_hi, k_range, n_points, q_rtol, workers)
        out.put(failed, res, None)
    inv = np.empty(nv, int)
    inv[order] = np.arange(nv)
    cat = {f: getattr(out, f)[inv] for f in _FIELDS}
    return FlutterSweepResult(**cat, q=grid, q_rtol=q_rtol)


def _workers(workers):
    if workers is None:
        workers = min(os.cpu_count() or 1, 4)
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers: must be a positive integer, got {workers}")
    return int(workers)


def _path(bt):
    """Order of the variations along the sweep and their arc length along it.

    The variations are points ``(GM, GB, GK)`` (each matrix scaled by its mean
    norm).  The given order is kept when it is a path between neighbours (a
    1-D sweep, whose path is at most twice the distance between its ends, or
    at most twice the path of the sorted order below); otherwise
    (multi-parameter grids, Monte-Carlo samples) the variations are sorted
    along their first principal direction.  A grid sorted so may still have
    distant neighbours: their anchors then disagree more often and more
    variations are tracked, which costs time, not accuracy.  The arc length is the interpolation
    variable of the continuation.
    """
    nv = bt.GM.shape[0]
    parts = []
    for X in (bt.GM, bt.GB, bt.GK):
        X = X.reshape(nv, -1)
        sc = np.linalg.norm(X.mean(axis=0))
        if sc > 0:
            parts.append(X / sc)
    X = np.concatenate(parts, axis=1)

    def length(o):
        return np.linalg.norm(np.diff(X[o], axis=0), axis=1)

    order = np.arange(nv)
    d = length(order)
    chord = np.linalg.norm(X[-1] - X[0])
    if d.sum() > 2.0 * chord:
        Xc = X - X.mean(axis=0)
        v = Xc[np.argmax(np.linalg.norm(Xc, axis=1))]
        for _ in range(30):
            w = Xc.T @ (Xc @ v)
            w /= max(np.linalg.norm(w), 1e-300)
            if np.allclose(w, v, rtol=0, atol=1e-10):
                break
            v = w
        o2 = np.argsort(Xc @ v, kind="stable")
        d2 = length(o2)
        if d2.sum() < 0.5 * d.sum():
            order, d = o2, d2
    return order, np.concatenate([[0.0], np.cumsum(d)])


def _tracked(sb, idx, q_lo, q_hi, k_range, n_points, q_rtol, workers):
    """Tracked sweeps of the variations ``idx`` with their crossing structure, in parts (threads)."""
    threads = max(1, min(workers, idx.size // _MIN_PER_THREAD))
    nparts = max(threads, -(-idx.size // _MAX_PER_PART))
    chunks = [c for c in np.array_split(idx, nparts) if c.size]

    def one(c):
        res, det = _sweep_core(sb.subset(c), q_lo, q_hi, k_range, n_points, q_rtol, detail=True)
        return res, det, c

    if len(chunks) == 1:
        return [one(chunks[0])]
    with ThreadPoolExecutor(threads) as ex:
        return list(ex.map(one, chunks))


class _Store:
    """Per variation (in sweep order): the answers and, for tracked ones, the crossing structure."""

    def __init__(self, nv, N):
        for f in _FIELDS:
            setattr(self, f, np.zeros(nv, int) if f in ("mode", "mode_D", "n_crossings", "unresolved_steps")
                    else np.zeros(nv, bool) if f == "unstable_at_start" else np.full(nv, np.nan))
        self.sig = [None] * nv
        self.g = np.full((nv, N), -np.inf)
        self.k_near = np.zeros(nv, bool)
        self.scale = np.zeros(nv)
        self.ev = {w: dict(j=np.full(nv, -1), q=np.full(nv, np.nan), lam=np.zeros(nv, complex),
                           slope=np.full(nv, np.nan), axis=np.zeros(nv, bool), next=np.full(nv, np.inf))
                   for w in "fd"}

    def put(self, idx, res, det):
        for f in _FIELDS:
            getattr(self, f)[idx] = getattr(res, f)
        if det is None:
            return
        for k, i in enumerate(idx):
            self.sig[i] = det["sig"][k]
        self.g[idx], self.k_near[idx], self.scale[idx] = det["g"], det["k_near"], det["scale"]
        for w in "fd":
            for key, arr in self.ev[w].items():
                arr[idx] = det[w][key]

    def third(self, a, b) -> int:
        """A tracked variation next to the interval ``a, b`` with the same crossing structure (-1 if none)."""
        for c in (self._prev(a), self._next(b)):
            if c >= 0 and self.sig[c] == self.sig[a] and all(ev["j"][c] == ev["j"][a] for ev in self.ev.values()):
                return c
        return -1

    def _prev(self, a):
        c = a - 1
        while c >= 0 and self.sig[c] is None:
            c -= 1
        return c

    def _next(self, b):
        c = b + 1
        while c < len(self.sig) and self.sig[c] is None:
            c += 1
        return c if c < len(self.sig) else -1

    def disagree(self, a, b, guard) -> str:
        """Why the variations between anchors ``a < b`` cannot be continued from them ('' if they can)."""
        if self.unresolved_steps[a] != self.unresolved_steps[b]:
            return "unresolved steps"
        if self.sig[a] != self.sig[b]:
            return "crossings differ"
        if self.k_near[a] or self.k_near[b]:
            return "k near the k_range limits"
        for w, ev in self.ev.items():
            if ev["j"][a] != ev["j"][b]:
                return f"deciding {w} branch differs"
            if ev["j"][a] < 0:
                continue
            sl = ev["slope"][[a, b]]
            if ev["axis"][a] or ev["axis"][b] or not np.all(np.isfinite(sl) & (sl > 0)):
                return f"deciding {w} crossing not a sign change"
            qa, qb = ev["q"][a], ev["q"][b]
            if abs(qa - qb) > _Q_JUMP * min(qa, qb):
                return f"deciding {w} q jumps"
            # A further candidate close above the deciding crossing may overtake it in between.
            if min(ev["next"][a] - qa, ev["next"][b] - qb) < abs(qa - qb) + _Q_GAP * min(qa, qb):
                return f"deciding {w} crossing close to another"
        if guard:
            ga, gb = self.g[a], self.g[b]
            if np.isfinite(ga).tolist() != np.isfinite(gb).tolist():
                return "margin"
            both = np.isfinite(ga)
            ga, gb = ga[both], gb[both]
            if np.any(np.maximum(ga, gb) > -_MARGIN):
                return "margin small"
            if np.any(np.abs(ga - gb) > _MARGIN_CHANGE * np.minimum(-ga, -gb)):
                return "margin changes"
        return ""


def _continue(sb, out, s, intervals, q_lo, q_hi, k_range, q_rtol, workers) -> np.ndarray:
    """Locate the deciding crossings of the variations inside ``intervals``; returns the variations that failed.

    In levels: every ``_SPLIT``-th part of an interval first (predicted from
    the anchors), then the parts between the located ones (predicted from
    the nearest located or tracked neighbours), so most predictions are close
    enough for one Newton step.
    """
    if not intervals:
        return np.zeros(0, int)
    var, A, B, C, lvl = ([] for _ in range(5))
    for a, b in intervals:
        i = np.arange(a + 1, b)
        level = np.zeros(i.size, int)
        k = 0
        while (level == 0).any():
            k += 1
            stride = max(1, int(round((b - a) / _SPLIT**k)))
            level[(level == 0) & ((i - a) % stride == 0)] = k
        var.append(i), A.append(np.full(i.size, a)), B.append(np.full(i.size, b)), lvl.append(level)
        C.append(np.full(i.size, out.third(a, b)))
    var, A, B, C, lvl = (np.concatenate(x) for x in (var, A, B, C, lvl))
    ok = np.ones(var.size, bool)
    tracked = np.array([x is not None for x in out.sig])
    found = {}
    for w, ev in out.ev.items():
        qc, lam = np.full(var.size, np.nan), np.zeros(var.size, complex)
        use = ev["j"][A] >= 0
        have = tracked & (ev["j"] >= 0)
        ev["j"][var[use]] = ev["j"][A[use]]
        for k in range(1, int(lvl.max(initial=0)) + 1):
            e = np.flatnonzero(use & (lvl == k))
            if e.size == 0:
                continue
            nodes = np.flatnonzero(have)
            pos = np.searchsorted(nodes, var[e])
            lo_, hi_ = nodes[pos - 1], nodes[pos]
            after, before = nodes[np.minimum(pos + 1, nodes.size - 1)], nodes[np.maximum(pos - 2, 0)]
            third = np.where((after > hi_) & (after <= B[e]), after,
                             np.where((before < lo_) & (before >= A[e]), before, C[e]))
            # A root near s = 0 (a coalescence there) is predicted from the tracked anchors only.
            flat = np.abs(ev["lam"][A[e]]) <= 1e-3 * out.scale[A[e]]
            lo_, hi_, third = np.where(flat, A[e], lo_), np.where(flat, B[e], hi_), np.where(flat, C[e], third)
            qc[e], lam[e], slope, good = _locate(sb, var[e], lo_, hi_, third, s, ev, out.scale, q_lo, q_hi, k_range,
                                                 q_rtol, workers)
            ok[e] &= good
            v = var[e[good]]
            ev["q"][v], ev["lam"][v], ev["slope"][v] = qc[e[good]], lam[e[good]], slope[good]
            have[v] = True
        found[w] = (np.flatnonzero(use), qc, lam)
    good = ok
    n, b = sb.n, sb.b
    for f in ("q_F", "V_F", "omega_F", "freq_hz_F", "k_F", "q_D", "V_D"):
        getattr(out, f)[var[good]] = np.nan
    out.mode[var[good]] = -1
    out.mode_D[var[good]] = -1
    for w, (e, qc, lam) in found.items():
        e = e[good[e]]
        qc, lam = qc[e], lam[e]
        v = var[e]
        j = out.ev[w]["j"][A[e]]
        mode = np.where(j < 2 * n, j // 2 + 1, -1)
        Vc = sb.V(qc)
        if w == "f":
            omega = np.abs(lam.imag)
            out.q_F[v], out.V_F[v], out.omega_F[v], out.freq_hz_F[v] = qc, Vc, omega, omega / (2 * np.pi)
            with np.errstate(divide="ignore", invalid="ignore"):
                out.k_F[v] = np.where(Vc > 0, omega * b / Vc, np.inf)
            out.mode[v] = mode
        else:
            out.q_D[v], out.V_D[v], out.mode_D[v] = qc, Vc, mode
    out.n_crossings[var[good]] = out.n_crossings[A[good]]
    out.unresolved_steps[var[good]] = out.unresolved_steps[A[good]]
    # Anchors that agree have the same branches unstable at q_lo (their ``sig``).
    out.unstable_at_start[var[good]] = out.unstable_at_start[A[good]]
    return var[~good]


def _interpolate(s, x, A, B, C, y):
    """Values at ``x`` of the polynomial through ``(s[A], y[A]), (s[B], y[B])`` and, where ``C >= 0``, ``(s[C], y[C])``."""
    sa, sb_, sc = s[A], s[B], s[np.maximum(C, 0)]
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(sb_ > sa, (x - sa) / (sb_ - sa), 0.5)
        lin = y[A] + t * (y[B] - y[A])
        # Newton's divided differences: the quadratic term through the third point.
        d1 = (y[B] - y[A]) / (sb_ - sa)
        d2 = ((y[C] - y[B]) / (sc - sb_) - (y[B] - y[A]) / (sb_ - sa)) / (sc - sa)
        quad = y[A] + d1 * (x - sa) + d2 * (x - sa) * (x - sb_)
    good = (C >= 0) & (sc != sa) & (sc != sb_) & (sb_ > sa) & np.isfinite(quad)
    return np.where(good, quad, lin)


def _locate(sb, var, A, B, C, s, ev, scale, q_lo, q_hi, k_range, q_rtol, workers):
    """Newton on the deciding branch of each variation ``var`` from the tracked crossings of ``A, B`` (and ``C``).

    The crossing's ``q``, root and slope are interpolated along the sweep
    (quadratic through a third tracked variation ``C`` of the same crossing
    structure, linear where ``C < 0``).  Returns ``q_c, lambda_c, slope, ok``;
    ``ok`` is False where the iteration left its bracket, the root moved off
    the interpolated branch, or its kind, direction or validity differs from
    the anchors'.
    """
    qA, qB = ev["q"][A], ev["q"][B]
    lA, lB = ev["lam"][A], ev["lam"][B]
    x = s[var]
    q_p = _interpolate(s, x, A, B, C, ev["q"])
    l_p = _interpolate(s, x, A, B, C, ev["lam"])
    sl = _interpolate(s, x, A, B, C, ev["slope"])
    h = np.maximum(np.abs(qB - qA), 0.02 * q_p)
    lo, hi = np.maximum(q_p - h, 0.5 * q_p), q_p + h
    real = (lA.imag == 0.0) & (lB.imag == 0.0)
    im = np.where(real, 0.0, l_p.imag)
    la = (lo - q_p) * sl + 1j * im
    lb = (hi - q_p) * sl + 1j * im

    near = np.maximum(np.abs(lB - lA), 1e-2 * np.abs(l_p)) + 1e-5 * scale[A]

    def run(c):
        qc, lam, slope, done = _first_steps(sb, var[c], np.where(real[c], l_p[c].real, l_p[c]), q_p[c], near[c],
                                           real[c], q_rtol)
        # Where the steps from the prediction did not converge: the bracketed iterations.
        e = np.flatnonzero(~done)
        if e.size:
            def mats_d(idx, q):
                return sb.pairs_d(var[c][e][idx], q)
            qc[e], lam[e], _, slope[e] = _newton(mats_d, lo[c][e], hi[c][e], la[c][e], lb[c][e], q_rtol)
        return qc, lam, slope

    chunks = [c for c in np.array_split(np.arange(var.size), max(1, min(workers, var.size // _MIN_PER_THREAD)))
              if c.size]
    if len(chunks) == 1:
        parts = [run(chunks[0])]
    else:
        with ThreadPoolExecutor(len(chunks)) as ex:
            parts = list(ex.map(run, chunks))
    qc, lam, slope = (np.concatenate(x) for x in zip(*parts))
    tiny = 1e-3 * h
    ok = np.isfinite(qc) & (qc > lo + tiny) & (qc < hi - tiny) & (qc >= q_lo) & (qc <= q_hi)
    ok &= np.isfinite(slope) & (slope > 0)
    ok &= np.abs(lam - l_p) <= near
    div_anchor = real | (np.abs(lA) <= 1e-5 * scale[A])
    div = (lam.imag == 0.0) | (np.abs(lam) <= 1e-5 * np.maximum(scale[A], 1e-300))
    ok &= div == div_anchor
    ok &= div | (lam.imag > 0)
    if k_range is not None:
        Vc = sb.V(qc)
        with np.errstate(divide="ignore", invalid="ignore"):
            kc = np.where(Vc > 0, np.abs(lam.imag) * sb.b / Vc, np.inf)
        ok &= div | ((kc >= k_range[0] - 1e-12) & (kc <= k_range[1] + 1e-12))
    return qc, lam, slope, ok


def _first_steps(sb, var, l_p, q_p, tol_move, real, q_rtol, n_steps=3):
    """Newton steps of ``Re lambda(q) = 0`` from the interpolated crossing ``q_p, l_p`` of each variation.

    The root nearest the prediction is continued by one shifted inverse
    iteration and Rayleigh-quotient iterations from the previous eigenvector
    (the prediction is close, so no fresh start is needed), its derivative
    from left and right eigenvectors; a variation is done when its step meets
    the convergence test of :func:`~.crossing._newton` (``|dq| <= q_rtol / 2``
    relative) within ``n_steps``.  Returns ``q_c, lambda_c, slope, done``.
    """
    E = var.size
    q, pred = q_p.astype(float).copy(), l_p.astype(complex).copy()
    qc, lam_c, slope = q.copy(), pred.copy(), np.full(E, np.nan)
    done = np.zeros(E, bool)
    x = None
    act = np.arange(E)
    for _ in range(n_steps):
        A, dA = sb.pairs_d(var[act], q[act])
        if x is None:
            x = np.ones((E, A.shape[-1]), complex)
        lam, xa = _continue_root(A, pred[act], x[act], False, tol_move[act])
        d = _derivative(A, dA, lam, xa)
        d = np.where(real[act], d.real, d)
        dr = d.real
        with np.errstate(divide="ignore", invalid="ignore"):
            qn = q[act] - lam.real / dr
        dq = qn - q[act]
        fine = np.isfinite(qn) & (dr > 0)
        ok = fine & (np.abs(dq) <= 0.5 * q_rtol * np.abs(qn))
        x[act] = xa
        qc[act], lam_c[act], slope[act] = np.where(fine, qn, q[act]), lam + d * np.where(fine, dq, 0.0), dr
        done[act[ok]] = True
        keep = fine & ~ok
        nxt = act[keep]
        q[nxt], pred[nxt] = qn[keep], (lam + d * dq)[keep]
        act = nxt
        if act.size == 0:
            break
    return qc, lam_c, slope, done
