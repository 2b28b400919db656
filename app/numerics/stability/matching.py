"""Step matching of tracked roots: which root at the next grid point continues each branch.

Nearest-neighbour matching of extrapolated branches, repeated and stationary roots, ordered real
roots, close pairs assigned from their symmetric functions; the roots are the eigenvalues of Eq. 14.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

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
#: A far-stable group (:func:`_deep_stable`) keeps its real parts left of this many times the
#: largest distance of its roots from their predictions.
_STRAY = 4.0
#: Roots closer than this times the largest root magnitude coincide (are interchangeable).
_COINCIDENT = 1e-9


def _sign(re: np.ndarray, floor) -> np.ndarray:
    """Sign of the real parts ``re``, 0 within ``floor`` of the axis."""
    return np.where(re > floor, 1, np.where(re < -floor, -1, 0))


def _spacing(w: np.ndarray):
    """Distance from each root to the nearest other root of its set that it does not coincide with,
    and per set whether two of its roots coincide (a repeated root).

    Repeated roots are common and exact in theory: identical actuators fed
    by one command keep their poles in the uncontrollable difference
    modes, Roger's lag roots repeat once per mode.  Such roots (equal to
    ``_COINCIDENT`` times the largest root magnitude) are interchangeable,
    so no assignment among them is ambiguous.
    """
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
    ``wb`` (root spacing, and which rows hold repeated roots).  The per-root
    detail is ``(r_row, st, alt_arg, r)``: the prediction ratio against the
    best competing root, the displacement ratio, that root's column, and the
    ratio against root or branch (0 where the match is certain).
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
    # Moving real roots in their order along the axis, where that is certain.
    real_a = moving & (np.abs(wa.imag) <= tol[:, None])
    real_b = ~still_c & (np.abs(wb.imag) <= tol[:, None])
    ordered = _order_real(wa, wb, p, real_a, real_b, moving)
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
    return p, ratio, step, sign, perm, (r_row, st, alt_arg, r)


def _order_real(wa, wb, p, real_a, real_b, moving) -> np.ndarray:
    """Match the real roots ``real_a`` of ``wa`` to the real roots ``real_b`` of ``wb`` in their order
    along the axis, in place in ``p`` (E, N), where that is certain; returns the rows where it was.

    Real roots cannot pass each other without colliding, and a collision's pair
    returns to the axis in the same order (the upper member is the larger real
    root).  So where both ends hold equally many such roots and no complex
    ``moving`` root of ``wa`` is matched to a real one (no pair left or
    reached the axis), the order along the axis is the assignment.
    """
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
    return ordered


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
    K = int(n_bad.max(initial=0))
    # The pairs do not depend on one another: each is formed and tested at once for every row and
    # rank (in blocks bounding the temporaries); only the bookkeeping of taken roots is sequential.
    block = max(1, (1 << 18) // max(E * N, 1))
    for k0 in range(0, K, block):
        ks = np.arange(k0, min(k0 + block, K))
        ce, ck = np.nonzero(n_bad[:, None] > ks[None, :])
        cr = order[ce, ks[ck]]
        r2, c1, c2, gm, a1, a2 = (x.reshape(-1) for x in
                                  _pair_candidates(Y, T, nh, wb, tb, p, shared, alt_col, tol, ce, cr))
        slot = np.full((E, ks.size), -1)
        slot[ce, ck] = np.arange(ce.size)
        for j, k in enumerate(ks):
            A = np.flatnonzero(ok & (n_bad > k))
            r = order[A, k]
            A, r = A[~used_r[A, r]], r[~used_r[A, r]]
            if A.size == 0:
                continue
            s_ = slot[A, j]
            rr2, cc1, cc2 = r2[s_], c1[s_], c2[s_]
            good = gm[s_] & ~used_r[A, rr2] & ~used_c[A, cc1] & ~used_c[A, cc2]
            Ag, rg, r2g = A[good], r[good], rr2[good]
            newp[Ag, rg], newp[Ag, r2g] = a1[s_][good], a2[s_][good]
            used_r[Ag, rg] = used_r[Ag, r2g] = True
            used_c[Ag, cc1[good]] = used_c[Ag, cc2[good]] = True
            ok[A[~good]] = False
    ok &= np.all(np.sort(newp, axis=1) == cols[None, :], axis=1)
    return np.where(ok[:, None], newp, p), ok


def _pair_candidates(Y, T, nh, wb, tb, p, shared, alt_col, tol, A, r):
    """The close pair of root ``r`` in row ``A`` (each of shape (C,)) for :func:`_resolve_pairs`.

    Returns its partner root ``r2``, the two roots ``c1, c2`` at ``tb`` nearest
    the pair's extrapolated symmetric functions, whether the pair is resolved
    (ignoring roots taken by other pairs of the row) and the roots assigned to
    ``r`` and ``r2``.
    """
    N = wb.shape[1]
    ia = np.arange(A.size)
    tgt = np.where(shared[A, r], p[A, r], alt_col[A, r])
    eq = p[A] == tgt[:, None]
    eq[ia, r] = False
    good = eq.sum(axis=1) == 1
    r2 = eq.argmax(axis=1)
    u, v = Y[A, :, r], Y[A, :, r2]
    mh = np.stack([0.5 * (u + v), (0.5 * (u - v)) ** 2], axis=2)
    m_p, d_p = _extrapolate(T[A], mh, nh[A], tb[A]).T
    z = np.sqrt(d_p)
    w = wb[A]
    c1 = np.abs(w - (m_p + z)[:, None]).argmin(axis=1)
    dz = np.abs(w - (m_p - z)[:, None])
    dz[ia, c1] = np.inf
    c2 = dz.argmin(axis=1)
    w1, w2 = w[ia, c1], w[ia, c2]
    m_b, d_b = 0.5 * (w1 + w2), (0.5 * (w1 - w2)) ** 2
    dist = np.minimum(np.abs(w - w1[:, None]), np.abs(w - w2[:, None]))
    dist[ia, c1] = np.inf
    dist[ia, c2] = np.inf
    iso = dist.min(axis=1) if N > 2 else np.full(A.size, np.inf)
    good &= np.abs(m_p - m_b) + np.sqrt(np.abs(d_p - d_b)) < 0.3 * iso
    ua, va = u[:, 2], v[:, 2]
    tl = tol[A]

    def closed(x, y):
        return (np.abs(x - np.conj(y)) <= tl) | ((x.imag == 0.0) & (y.imag == 0.0))

    cl = closed(ua, va) & closed(w1, w2)
    # One conjugate pair (or two real roots of one): shared identity, the upper convention.
    hi_a = (ua.imag > va.imag) | ((ua.imag == va.imag) & (ua.real >= va.real))
    hi_b = (w1.imag > w2.imag) | ((w1.imag == w2.imag) & (w1.real >= w2.real))
    keep1 = np.where(cl, hi_a == hi_b, False)
    cont = good & ~cl
    nA = nh[A]
    for K in (2, 3):
        g = np.flatnonzero(cont & (nA == K))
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
    good &= cl | (nA >= 2)
    return r2, c1, c2, good, np.where(keep1, c1, c2), np.where(keep1, c2, c1)


def _components(src: np.ndarray, dst: np.ndarray, n: int) -> np.ndarray:
    """Connected-component label (its smallest node) of each of ``n`` nodes joined by the edges ``src -- dst``."""
    lab = np.arange(n)
    while True:
        m = np.minimum(lab[src], lab[dst])
        new = lab.copy()
        np.minimum.at(new, src, m)
        np.minimum.at(new, dst, m)
        new = new[new]  # pointer jumping: follow labels to their own labels
        if np.array_equal(new, lab):
            return lab
        lab = new


def _deep_stable(wa, wb, pred, p, sign, r, st, names=None, far=True):
    """Unclear steps whose doubt lies only among roots far in the stable half-plane, ``E`` rows.

    A crossing needs a branch at or right of the imaginary axis.  The roots
    that make the step unclear (:func:`_unclear`: prediction ratio above the
    threshold, or not sharp while moving by more than half the local
    spacing, or a root shared) and the roots they compete for fall into
    groups that share no root.  In a group whose roots, their predictions
    and every root it could be given keep real parts left of ``-d``, no
    choice makes a real part change sign at either end, nor would a branch
    reach the axis within the step: ``d`` is the largest displacement any
    assignment within the group implies (the branch would have to move
    twice its chord away), or, if smaller, ``_STRAY`` times how far the
    group's roots lie from its predictions (a crowd moving together, as
    Roger's near-repeated lag roots do, strays little from the paths its
    history draws).  Such a group is settled by its optimal assignment.  A step is
    settled when every group in doubt is; ``r, st`` are the per-root detail
    of :func:`_step_match`, ``sign`` its sign flags.  With ``names`` (E, N),
    a code per branch of ``wa``, only groups of one name are settled (Roger's
    lag roots, repeated once per mode, share theirs): the branch identities
    are then certain as far as any answer names them.
    Returns per row ``ok``, the assignment (E, N), and per root the label
    (1, 2, ...) of its settled group, 0 outside them (E, N): within a group
    the step leaves the branch identities uncertain (:func:`~.tracking._locus`
    re-tracks the locus where such a group mixes names on a branch that
    nears the axis).

    A group whose roots coincide at the step's start (to ``_COINCIDENT``, as
    Roger's lag roots of one value do near ``V = 0``) is settled too, wherever
    it lies: its branches pass through one point, so every assignment gives
    each of them the same start and the same set of ends, and no choice can
    add, lose or move a crossing; which of the coincident branches continues
    where has no meaning to lose.  Such groups are not labelled uncertain.
    ``far=False`` (a locus with every step resolved) settles only these.
    """
    E, N = wa.shape
    ok = np.zeros(E, bool)
    newp = p.copy()
    doubt = np.zeros((E, N), int)
    ar = np.arange(N)
    for e in range(E):
        pe = p[e]
        D = np.abs(pred[e][:, None] - wb[e][None, :])
        Dx = D.copy()
        Dx[ar, pe] = np.inf
        thr = _AMBIGUOUS_SIGN if sign[e] else _AMBIGUOUS
        shared = np.bincount(pe, minlength=N)[pe] > 1
        # The roots that make the step unclear (see _unclear).
        bad = shared | (r[e] > thr) | ((r[e] > _CLOSE) & (st[e] > _STEP))
        if not bad.any():
            continue
        # Groups: connected components over rows 0..N-1 and columns N..2N-1.
        bi = np.flatnonzero(bad)
        src = np.concatenate([ar, bi, bi])
        dst = np.concatenate([N + pe, N + Dx[bi].argmin(axis=1), Dx[:, pe[bi]].argmin(axis=0)])
        # A root two branches share leaves another root no branch was given: it joins the group of
        # the branch predicted nearest it.  Groups still given more (or fewer) roots than they have
        # branches are taken together: over all of them the counts agree, as every other group is square.
        free = np.setdiff1d(ar, pe)
        if free.size:
            src, dst = np.concatenate([src, D[:, free].argmin(axis=0)]), np.concatenate([dst, N + free])
        root = _components(src, dst, 2 * N)
        odd = np.flatnonzero(np.bincount(root[:N], minlength=2 * N) != np.bincount(root[N:], minlength=2 * N))
        if odd.size:
            root = np.where(np.isin(root, odd), odd.min(), root)
        pr = pe.copy()
        settled = np.zeros(N, int)
        same = np.zeros(N, bool)
        tol = _COINCIDENT * max(float(np.abs(wa[e]).max()), 1e-300)
        for g in np.unique(root[:N][bad]):
            rows, cols = np.flatnonzero(root[:N] == g), np.flatnonzero(root[N:] == g)
            Dg = D[np.ix_(rows, cols)]
            a, c = linear_sum_assignment(Dg)
            pg = cols[c]
            if np.abs(wa[e, rows] - wa[e, rows[0]]).max() <= tol:
                pr[rows[a]] = pg
                same[rows] = True
                continue
            if not far or (names is not None and np.ptp(names[e, rows]) > 0):
                continue
            # The largest move any assignment within the group implies, or (where the predictions
            # draw the group's paths well) how far its roots stray from them: the worst prediction
            # error of the assignment and of any root to its nearest prediction, with a margin.
            move = max(np.abs(wb[e, pg] - wa[e, rows[a]]).max(), np.abs(pred[e, rows] - wa[e, rows]).max(),
                       np.abs(wb[e, cols][None, :] - wa[e, rows][:, None]).min(axis=1).max())
            d = min(move, _STRAY * max(Dg[a, c].max(), Dg.min(axis=0).max()))
            right = max(wa[e, rows].real.max(), pred[e, rows].real.max(), wb[e, cols].real.max())
            if d > 0.0 and right < -d:
                pr[rows[a]] = pg
                settled[rows] = settled.max() + 1
        if not (settled.any() or same.any()):
            continue
        left = (settled == 0) & ~same
        clear = (np.all(np.sort(pr) == ar) and r[e][left].max(initial=0.0) <= thr
                 and np.where(r[e] > _CLOSE, st[e], 0.0)[left].max(initial=0.0) <= _STEP)
        if clear:
            ok[e], newp[e], doubt[e] = True, pr, settled
    return ok, newp, doubt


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
