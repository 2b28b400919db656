"""Batched stability boundaries of many structural variations sharing one Eq. 13 model.

Stacked Eq. 14 eigenvalues of the variations (Eqs. 16, 17, 21), tracked together; only the crossings
that decide each variation's flutter and divergence are located; parts run in threads.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .crossing import _newton, _refine, _start_index
from .path import _check_counts, _q_bounds, _search_grid
from .results import FlutterSweepResult
from .stacks import _sweep_inputs
from .tracking import _track_batch

__all__ = ["flutter_sweep"]

#: Default grid of the batched sweep; eigenvalue cost per variation scales with it.
_N_POINTS_SWEEP = 12


def flutter_sweep(GM, GB, GK, A0, A1, A2, D, E, R, b, q_range=None, *, V_range=None,
                  condition: str = "nonmatched", V=None, rho=None, k_range=None,
                  n_points: int = _N_POINTS_SWEEP, q_rtol: float = 1e-6,
                  workers: int | None = None, continuation: bool = True) -> FlutterSweepResult:
    """Flutter and divergence boundaries of many structural variations at once.

    The batched counterpart of :func:`~.search.flutter_search` for the paper's use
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
    :func:`~.search.flutter_search` gives for that structure.

    With ``continuation`` (default, 24 variations or more) the tracked locus
    is computed only for anchor variations along the sweep (every 32nd, and
    more where needed); between two anchors with the same crossings, deciding
    branches and kinds, smoothly changing deciding ``q`` and damping margins
    of the other branches not small, each deciding crossing is predicted by
    interpolation along the sweep and located by Newton iterations on its
    branch (:mod:`.continuation`).  Intervals whose anchors disagree are cut
    and their parts tracked; a variation whose Newton iteration fails is
    tracked.  The variations are taken in the given order when it is a path
    (a 1-D sweep), otherwise sorted along their first principal direction
    (Monte-Carlo samples, grids).  Answers agree with the tracked sweep to
    ``q_rtol``; ``n_crossings`` and ``unresolved_steps`` of a continued
    variation are its anchors'.

    Parameters
    ----------
    GM, GB, GK : array_like, shape (N_var, n, n) or (n, n)
        Generalized mass, damping and stiffness of each variation (leading
        axes are broadcast against each other and flattened).
    A0, A1, A2, D, E, R, b :
        Shared Eq. 13 approximation and semichord, as in
        :func:`app.numerics.statespace.aeroelastic_state_matrix`.
    q_range, V_range, condition, V, rho :
        As in :func:`~.search.flutter_search`.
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
    continuation : bool, optional
        Continue the deciding crossings along the sweep between tracked
        anchor variations (default); False tracks every variation.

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
    if continuation:
        from .continuation import _sweep_continued

        return _sweep_continued(bt, q_lo, q_hi, _k_range(k_range), int(n_points), float(q_rtol), workers)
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
            "unresolved_steps", "unstable_at_start")}
    return FlutterSweepResult(**cat, q=res[0].q, q_rtol=q_rtol)


def _sweep_core(bt, q_lo: float, q_hi: float, k_range, n_points: int, q_rtol: float, detail: bool = False):
    """Body of :func:`flutter_sweep` on a validated batch (see there); ``bt`` provides the stacked matrices.

    With ``detail`` also returns the crossing structure of every variation
    (:func:`_structure`), which the continuation along the sweep compares
    between neighbouring variations.
    """
    nv, n, N = bt.GM.shape[0], bt.n, bt.N

    # Grid and reference point exactly as the single-case search.
    grid = _search_grid(bt, q_lo, q_hi, int(n_points))
    W0 = bt.identify(float(grid[0]))
    roots, unresolved = _track_batch(bt, grid, W0)

    # Events: a branch enters or leaves Re > floor between grid points.
    fl = 1e-9 * np.maximum(np.abs(roots).max(axis=2), 1e-300)  # (N_var, n_q)
    U = roots.real > fl[:, :, None]
    at_start = U[:, _start_index(grid, q_lo)]  # (N_var, N): unstable at the range's low end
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
    slope = np.full(ne, np.nan)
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
            qc[sgn], lam[sgn], _, slope[sgn] = _newton(mats_d, qa[sgn], qb[sgn], la[sgn], lb[sgn], q_rtol)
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
    res = FlutterSweepResult(q_F=q_F, V_F=V_F, omega_F=w_F, freq_hz_F=w_F / (2 * np.pi), k_F=k_F, mode=mode_F,
                             q_D=q_D, V_D=V_D, mode_D=mode_D, n_crossings=n_cross,
                             unresolved_steps=unresolved, unstable_at_start=at_start.any(axis=1), q=grid,
                             q_rtol=q_rtol)
    if not detail:
        return res
    ev = dict(v=ev_v, i=ev_i, j=ev_j, up=up, axis=axis, div=is_div, valid=is_valid, located=located, qa=qa, qb=qb,
              qc=qc, lam=lam, slope=slope, k=np.where(located, kc, np.nan))
    if k_range is not None:
        ev["k_a"], ev["k_b"] = k_of(la, qa), k_of(lb, qb)
    return res, _structure(nv, roots, grid, q_lo, U, ev, f, d, k_range, at_start)


def _structure(nv, roots, grid, q_lo, U, ev, f, d, k_range, at_start) -> dict:
    """Per variation: the crossing structure and the damping margins of one tracked sweep.

    ``sig``: the events as ``(branch, destabilizing, divergence, valid)``,
    sorted, and the branches unstable at ``q_lo`` (``at_start``); ``f, d``:
    the deciding flutter and divergence events (branch, ``q``, root, ``d Re lambda / dq``, or branch -1) and the lowest ``q`` a
    further candidate of the same kind can have (``next``); ``g``
    (N_var, N): per branch, the largest ``Re lambda / |lambda|`` at the grid
    points in range where the branch and its neighbouring points are stable (how close a branch without a crossing comes to the axis);
    ``k_near``: a flutter event within 5 % of the ``k_range`` width of its limits.
    """
    nv_, nq, N = roots.shape
    scale = np.abs(roots).max(axis=(1, 2))
    g_all = roots.real / np.maximum(np.abs(roots), 1e-3 * np.maximum(scale, 1e-300)[:, None, None])
    mask = U.copy()
    mask[:, 1:] |= U[:, :-1]
    mask[:, :-1] |= U[:, 1:]
    mask[:, grid < q_lo] = True
    g = np.where(mask, -np.inf, g_all).max(axis=1)
    sig = [[] for _ in range(nv)]
    for e in range(ev["v"].size):
        sig[ev["v"][e]].append((int(ev["j"][e]), bool(ev["up"][e]), bool(ev["div"][e]), bool(ev["valid"][e])))
    # Lowest q a further candidate of the deciding kind can have (its crossing, or its bracket's lower end).
    q_low = np.where(ev["located"], ev["qc"], ev["qa"])
    cand = ev["up"] & ev["valid"]
    k_near = np.zeros(nv, bool)
    if k_range is not None:
        margin = 0.05 * (k_range[1] - k_range[0])
        fl = ~ev["div"]
        for lim in k_range:
            if lim <= 0.0:
                continue  # no flutter crossing has k < 0
            near = np.zeros(ev["v"].size, bool)
            for key in ("k", "k_a", "k_b"):
                with np.errstate(invalid="ignore"):
                    near |= np.abs(ev[key] - lim) <= margin
            np.logical_or.at(k_near, ev["v"][near & fl], True)

    def pick(sel, want_div):
        has = sel >= 0
        nxt = np.full(nv, np.inf)
        if ev["j"].size == 0:
            return dict(j=np.full(nv, -1), q=np.full(nv, np.nan), lam=np.zeros(nv, complex),
                        slope=np.full(nv, np.nan), axis=np.zeros(nv, bool), next=nxt)
        e = np.where(has, sel, 0)
        other = cand & (ev["div"] == want_div)
        other[sel[has]] = False
        np.minimum.at(nxt, ev["v"][other], q_low[other])
        return dict(j=np.where(has, ev["j"][e], -1), q=np.where(has, ev["qc"][e], np.nan),
                    lam=np.where(has, ev["lam"][e], 0), slope=np.where(has, ev["slope"][e], np.nan),
                    axis=has & ev["axis"][e], next=nxt)

    return dict(sig=[(tuple(sorted(x)), tuple(np.flatnonzero(at_start[v]).tolist())) for v, x in enumerate(sig)],
                f=pick(f, False), d=pick(d, True), g=g, k_near=k_near, scale=scale)
