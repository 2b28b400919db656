"""Crossings of the imaginary axis on tracked Eq. 14 branches: location, slope, kind, record.

Safeguarded Newton on ``Re lambda(q)`` with ``d lambda / dq = u^H A' x / u^H x`` (left/right
eigenvectors, ``dA/dq`` of Eq. 14), bisection off an undamped axis, single-root continuation.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from .matching import _sign
from .results import Crossing, StartRoot


def _re_floor(w: np.ndarray) -> float:
    """Real parts below this are numerically zero (e.g. rigid-body roots at q = 0)."""
    return 1e-9 * max(float(np.abs(w).max(initial=0.0)), 1e-300)


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-300)


_getrf, _getrs = lapack.zgetrf, lapack.zgetrs
#: Rayleigh-quotient iterations stop at this residual ``|A x - lam x| / sum|A|``, or at their
#: round-off floor (:func:`_stalled`).  ``sum|A|`` of an FM model's Eq. 14 matrix is
#: ~1e6 |lam| (stiffness rows ~ omega^2), so a looser stop leaves roots 1e-7 off in relative terms:
#: noise of the order of ``q_rtol`` on ``Re lambda`` that the Newton iterations then chase.
_RES_TOL = 1e-15


def _stalled(res, prev):
    """Rayleigh-quotient iterations at their round-off floor: the residual no longer falls tenfold, and is
    below ``1e-13 sum|A|`` already (a root converging slowly, near a coalescence, goes on iterating)."""
    return (res < 1e-13) & (res > 0.1 * prev)


def _root_at(A: np.ndarray, lam_pred: np.ndarray, x0: np.ndarray | None, fresh: bool, each: bool = False):
    """Continue one root per matrix: the eigenpair of ``A[e]`` nearest ``lam_pred[e]``.

    Shifted inverse iteration at the predicted root (which picks the root
    nearest the prediction), then Rayleigh-quotient iterations to round-off
    (``_RES_TOL``).  Returns
    ``lam, x, ok``; ``ok`` is False where the residual did not reach round-off
    or the root moved further than its prediction allows, and the caller then
    falls back to a full eigenvalue solution.  ``each``: one matrix at a
    time (:func:`_root_at_each`; the same iterations without the per-call
    cost of numpy's stacked solves, for the few roots of a single-case
    search).  Sweeps keep the stacked solves whatever their size, so a sweep
    split into parts gives the bits of the whole.
    """
    E, N = A.shape[0], A.shape[-1]
    nrm = np.maximum(np.abs(A).sum(axis=(1, 2)), 1e-300)
    # A shift exactly on an eigenvalue would make the solve singular.
    sig = lam_pred + (1e-10 * nrm) * (1 + 1j)
    x = np.ones((E, N), complex) / np.sqrt(N) if x0 is None else _unit(x0.astype(complex))
    n_fixed = 3 if (fresh or x0 is None) else 1
    if each:
        return _root_at_each(A, sig, x, nrm, n_fixed)
    Ac = A.astype(complex)
    eye = np.eye(N)
    lam = sig.copy()
    res = np.full(E, np.inf)
    prev = res.copy()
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
            act = act[(res[act] >= _RES_TOL) & ~_stalled(res[act], prev[act])]
            if act.size == 0:
                break
            prev[act] = res[act]
            sig[act] = lam[act] + (1e-14 * nrm[act]) * (1 + 1j)
    ok = np.isfinite(lam) & (res < 1e-11)
    return lam, x, ok


def _shifted_lu(a: np.ndarray, sig: complex):
    """LU factors of ``a - sig I`` (LAPACK ``zgetrf``), or None where a pivot is exactly zero."""
    m = np.array(a, dtype=complex, order="F")
    m.flat[:: a.shape[0] + 1] -= sig
    lu, piv, info = _getrf(m, overwrite_a=True)
    return None if info != 0 else (lu, piv)


def _root_at_each(A, sig, x, nrm, n_fixed):
    """:func:`_root_at` one matrix at a time (arguments prepared there): ``lam, x, ok``."""
    E = A.shape[0]
    lam = sig.copy()
    ok = np.zeros(E, bool)
    for e in range(E):
        a = A[e]
        s = complex(sig[e])
        xe = x[e]
        res = prev = np.inf
        f = _shifted_lu(a, s)
        for it in range(n_fixed + 4):
            if f is None:
                break
            y = _getrs(*f, xe)[0]
            xe = y / max(np.linalg.norm(y), 1e-300)
            Ax = a @ xe
            la = np.vdot(xe, Ax)
            res = np.linalg.norm(Ax - la * xe) / nrm[e]
            lam[e] = la
            if it + 1 >= n_fixed:
                if res < _RES_TOL or _stalled(res, prev):
                    break
                prev = res
                f = _shifted_lu(a, la + (1e-14 * nrm[e]) * (1 + 1j))
        x[e] = xe
        ok[e] = f is not None and np.isfinite(lam[e]) and res < 1e-11
    return lam, x, ok


def _root_by_eigvals(A, lam_pred):
    """Fallback of :func:`_root_at`: full eigen solution, the root nearest the prediction."""
    w, v = np.linalg.eig(A)
    j = np.abs(w - lam_pred[:, None]).argmin(axis=1)
    e = np.arange(A.shape[0])
    return w[e, j], _unit(v[e, :, j])


def _continue_root(A, lam_pred, x0, fresh, tol_move, each=False):
    """Root of ``A[e]`` nearest ``lam_pred[e]`` with its right eigenvector; see :func:`_root_at`."""
    lam, x, ok = _root_at(A, lam_pred, x0, fresh, each)
    ok &= np.abs(lam - lam_pred) <= tol_move
    if not np.all(ok):
        bad = np.flatnonzero(~ok)
        lam[bad], x[bad] = _root_by_eigvals(A[bad], lam_pred[bad])
    # A real branch (real prediction) stays real: complex arithmetic leaves a round-off Im.
    real = (lam_pred.imag == 0.0) & (np.abs(lam.imag) <= 1e-8 * np.abs(lam) + 1e-300)
    lam[real] = lam[real].real
    return lam, x


def _continue(mats, idx, q, lam_pred, x0, fresh, tol_move, each=False):
    """Root nearest ``lam_pred`` of the Eq. 14 matrices ``mats(idx, q)``; see :func:`_root_at`."""
    return _continue_root(mats(idx, q), lam_pred, x0, fresh, tol_move, each)


def _left_vector(A, lam, x, each=False):
    """Left eigenvectors ``u`` (``u^H A = lam u^H``) by one inverse iteration at the converged root."""
    N = A.shape[-1]
    nrm = np.maximum(np.abs(A).sum(axis=(1, 2)), 1e-300)
    sig = lam + (1e-13 * nrm) * (1 + 1j)
    if each:
        u = np.empty(x.shape, complex)
        for e in range(A.shape[0]):
            f = _shifted_lu(A[e], complex(sig[e]))
            if f is None:
                return None
            u[e] = _getrs(*f, x[e], trans=2)[0]
        return _unit(u)
    AH = np.conj(np.swapaxes(A, -1, -2)).astype(complex) - np.conj(sig)[:, None, None] * np.eye(N)
    try:
        u = np.linalg.solve(AH, x[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        return None
    return _unit(u)


def _derivative(A, dA, lam, x, each=False):
    """``d lambda / dq = u^H A' x / u^H x`` (first-order eigenvalue perturbation); NaN where defective."""
    u = _left_vector(A, lam, x, each)
    if u is None:
        return np.full(lam.shape, np.nan + 0j)
    den = np.einsum("ei,ei->e", u.conj(), x)
    num = np.einsum("ei,eij,ej->e", u.conj(), dA, x)
    small = np.abs(den) < 1e-10
    with np.errstate(divide="ignore", invalid="ignore"):
        d = num / den
    d[small] = np.nan
    return d


def _newton(mats_d, qa, qb, la, lb, q_rtol, max_iter=40, each=False):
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
    slope_c`` (``d Re lambda / dq``); ``each`` as in :func:`_root_at`.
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
        lam, xa = _continue_root(A, pred[act], x0, fresh, tol, each)
        fresh = False
        d = _derivative(A, dA, lam, xa, each)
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


def _refine(mats, N, qa, qb, la, lb, axis, floor, q_rtol, max_iter=100, each=False):
    """Bisection of the predicate ``Re lambda > floor`` for axis events (an undamped branch leaving ``Re = 0``).

    ``qa < qb`` bracket each event, ``la, lb`` are the branch roots there;
    the branch sits on ``Re = 0`` at one end, e.g. an undamped coalescence
    where ``Re`` grows like ``sqrt(q - q_c)``, so no derivative exists at the
    crossing.  Stops at ``|dq| / q <= q_rtol / 2``.  Returns ``q_c, lambda, x``;
    ``each`` as in :func:`_root_at`.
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
        lam, x = _continue(mats, act, qt, pred, x0, fresh=not np.all(have), tol_move=tol_move, each=each)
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
        lam_c[miss], x_c[miss] = _continue(mats, miss, qc[miss], lam_c[miss], None, True, tol_move, each)
    return qc, lam_c, x_c


def _slope(sweep, qc, lam) -> float:
    """``d Re(lambda)/dq`` at ``qc`` from left/right eigenvectors and the exact ``dA/dq``."""
    A, dA = sweep.paired_d(None, np.array([qc]))
    lam_a = np.array([lam], complex)
    lam_r, x = _continue_root(A, lam_a, None, True, 1e-6 * np.abs(lam_a) + 1e-300, each=True)
    return float(_derivative(A, dA, lam_r, x, each=True)[0].real)


def _classify(lam: complex, scale: float) -> str:
    """Divergence for a real root, or a root at the origin to round-off (a coalescence at s = 0)."""
    if lam.imag == 0.0 or abs(lam) <= 1e-5 * max(scale, 1e-300):
        return "divergence"
    return "flutter"


def _in_k_range(kind, k, k_range) -> bool:
    if k_range is None or kind == "divergence":
        return True
    return k_range[0] - 1e-12 <= k <= k_range[1] + 1e-12


def _crossing_record(kind, up, q, V, rho, omega, b, eigenvalue, slope, xi, mode, branch_kind, branch_omega0,
                     k_range, method, q_rtol) -> Crossing:
    """The :class:`Crossing` of a located root ``eigenvalue`` at ``q, V`` (state space and p-k).

    ``up``: destabilizing; ``k = omega b / V`` (inf at ``V = 0``); ``xi``: the
    modal part of the eigenvector (participation ``|xi| / max |xi|``); valid
    where ``k`` lies in ``k_range`` (None: no limit; divergence always valid).
    """
    k = omega * b / V if V > 0 else float("inf")
    a = np.abs(xi)
    return Crossing(
        kind=kind, direction="destabilizing" if up else "stabilizing", q=float(q), V=float(V), rho=rho,
        omega=float(omega), freq_hz=float(omega / (2 * np.pi)), k=float(k),
        eigenvalue=complex(eigenvalue), slope=float(slope), mode=mode, branch_kind=branch_kind,
        branch_omega0=float(branch_omega0), participation=a / max(a.max(), 1e-300),
        valid=_in_k_range(kind, k, k_range), method=method, q_rtol=q_rtol,
    )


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


def _start_index(q: np.ndarray, q_lo: float) -> int:
    """Grid point of the range's low end: the search grids hold ``q_lo`` (or start above it)."""
    i = int(np.searchsorted(q, q_lo - 1e-12 * max(abs(float(q[-1])), 1e-300)))
    return min(i, q.size - 1)


def _start_roots(sweep, locus, W, q_lo: float) -> tuple[StartRoot, ...]:
    """Roots of the tracked locus in the right half-plane at ``q_lo`` (real part above the round-off
    floor of :func:`_sign_changes`): the case is unstable from the range's low end on.

    A complex pair is listed once, by its upper member (a pair near ``s = 0`` is of kind divergence,
    as a crossing there would be).  A real root tracked on a lag branch (real roots trade identities
    where they crowd) is named by the structural mode its eigenvector's modal part matches best
    (``GM``-weighted, undamped modes of ``GM, GK`` in ascending order).
    """
    i = _start_index(locus.q, q_lo)
    w = locus.roots[i]
    q = float(locus.q[i])
    scale = float(np.abs(W[i]).max(initial=0.0))
    out = []
    for j in np.flatnonzero(w.real > _re_floor(W[i])):
        lam = complex(w[j])
        if lam.imag < 0:
            continue  # the matrix is real: the pair's upper member is listed (also for a pair near s = 0)
        kind = _classify(lam, scale)
        br = locus.branches[j]
        mode, branch_kind, omega0 = br.mode, br.kind, float(br.omega0)
        if kind == "divergence" and br.kind == "lag":
            mode, omega0 = _structural_mode(sweep, q, lam)
            branch_kind = "structural"
        out.append(StartRoot(kind=kind, q=q, V=float(sweep.V(q)), eigenvalue=lam, mode=mode,
                             branch_kind=branch_kind, branch_omega0=omega0))
    return tuple(out)


def _structural_mode(sweep, q: float, lam: complex) -> tuple[int, float]:
    """1-based undamped mode of ``GM, GK`` that the root ``lam``'s eigenvector at ``q`` matches best, and its
    natural frequency (rad/s; 0 for a mode of negative stiffness)."""
    import scipy.linalg as sla

    sys_ = sweep.system
    n = sys_.n
    _lam, x = _continue_root(sweep.paired(None, np.array([q])), np.array([lam]), None, True,
                             np.array([1e-6 * abs(lam) + 1e-300]), each=True)
    GM, GK = np.asarray(sys_.GM), np.asarray(sys_.GK)
    mu, chi = sla.eigh(0.5 * (GK + GK.T), 0.5 * (GM + GM.T))
    j = int(np.argmax(np.abs(chi.T @ GM @ x[0][:n])))
    return j + 1, float(np.sqrt(max(mu[j], 0.0)))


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
                                              la.astype(complex), lb.astype(complex), q_rtol, each=True)
    if ax:
        qa, qb, la, lb, axis, fl = (np.array(c) for c in zip(*ax))
        qc_a, lam_a, vec_a = _refine(sweep.paired, sweep.N, qa.astype(float), qb.astype(float),
                                     la.astype(complex), lb.astype(complex), axis.astype(bool),
                                     fl.astype(float), q_rtol, each=True)
    found = []
    for i0, i1, j, up, how, r in events:
        if how == "sign":
            qc, lam, vec, slope = float(qc_s[r]), complex(lam_s[r]), vec_s[r], float(slope_s[r])
        elif how == "axis":
            qc, lam, vec, slope = float(qc_a[r]), complex(lam_a[r]), vec_a[r], None
        else:
            qc, lam = float(q[r]), complex(locus.roots[r, j])
            lam_r, vec = _continue_root(sweep.paired(None, np.array([qc])), np.array([lam]), None, True,
                                        np.array([1e-6 * abs(lam) + 1e-300]), each=True)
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
        if slope is None:
            slope = _slope(sweep, qc, lam)
        br = locus.branches[j]
        found.append(_crossing_record(kind, up, qc, Vc, sweep.rho, omega, b, lam, slope, vec[:n], br.mode, br.kind,
                                      br.omega0, sys_.k_range, sweep.method, q_rtol))
    found.sort(key=lambda c: c.q)
    valid = tuple(c for c in found if c.valid)
    spurious = tuple(c for c in found if not c.valid)
    return valid, spurious
