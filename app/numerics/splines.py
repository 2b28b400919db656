"""Splines from structural DOFs to the boxes of a doublet lattice.

Every spline returns three matrices on the same structural columns::

    z_k   = G_k u      displacement (+z) at the boxes' 1/4-chord points
    z_j   = G_j u      displacement (+z) at the 3/4-chord points
    dz_j  = G_x u      streamwise slope dz/dx at the 3/4-chord points

and forces go back by the transpose: box forces ``f`` (+z, at the
1/4-chord points) do the virtual work ``u^T G_k^T f`` on the structure.
Because each spline reproduces rigid motions exactly, ``G_k^T`` conserves the
total force and moment.  Axes are those of :mod:`app.numerics.dlm`
(x aft, y right, z up), lengths in the structure's unit.

Surface spline
--------------
Harder & Desmarais' infinite-plate (thin-plate) spline, *J. Aircraft* 9(2),
1972, on the grids' planform coordinates ``(x, y)`` and their out-of-plane
translation (NASTRAN component 3, T3)::

    w(x, y) = a0 + a1 x + a2 y + sum_i F_i r_i^2 ln r_i^2
    [K  P] [F]   [w_s]
    [P' 0] [a] = [ 0 ],   K_il = r_il^2 ln r_il^2,  P = [1 x y]

It interpolates the grid values, reproduces linear fields (heave, pitch,
roll) exactly and needs at least three non-collinear grids.

Beam spline
-----------
For stick models, in the manner of NASTRAN's SPLINE2: grids on a straight
elastic axis ``a0 + s e`` in the xy plane (``e`` unit, from the first grid
to the last) with three DOFs each, NASTRAN components T3, R1, R2 (rotations
right-handed about x and y, rad).  The rotation vector ``r = (R1, R2, 0)``
gives the bending slope ``dw/ds = (r x e)_z`` and the twist ``t = r . e``
(for an axis along +y: ``dw/dy = R1`` and ``t = R2``, nose-up positive).
Along the axis ``w`` is a Hermite cubic in the grid values and slopes, ``t``
is linear; beyond the end grids both continue linearly with the end slope
and constant twist.  A point ``p`` off the axis moves with the section::

    z(p) = w(s) + t(s) (e x d)_z,   d = p - a0 - s e,  s = e . (p - a0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SplineMatrices", "beam_spline", "surface_spline", "thin_plate_weights"]


@dataclass
class SplineMatrices:
    """Structural DOFs to box displacements and slopes (see the module docstring).

    Attributes
    ----------
    G_k, G_j, G_x : ndarray (n_box, n_s)
    """

    G_k: np.ndarray
    G_j: np.ndarray
    G_x: np.ndarray


def _points(p, name: str, dim: int) -> np.ndarray:
    arr = np.asarray(p, dtype=float)
    if arr.ndim != 2 or arr.shape[1] < dim or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: need an (n, {dim}) array of finite coordinates, got shape {arr.shape}")
    return arr[:, :dim]


def _r2logr2(d2: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d2 > 0.0, d2 * np.log(np.where(d2 > 0.0, d2, 1.0)), 0.0)


def thin_plate_weights(grids_xy, points_xy) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-plate spline interpolation weights for values and x-slopes.

    Parameters
    ----------
    grids_xy : array_like (n_s, 2)
        Planform coordinates of the structural grids (at least three, not
        collinear, no two coincident).
    points_xy : array_like (n_p, 2)
        Where the interpolated field is wanted.

    Returns
    -------
    W : ndarray (n_p, n_s)
        ``w(points) = W w_s``.
    W_x : ndarray (n_p, n_s)
        ``dw/dx(points) = W_x w_s``.

    Raises
    ------
    ValueError
        If the grids are fewer than three, collinear or coincident.

    Examples
    --------
    >>> g = [[0, 0], [1, 0], [0, 1], [1, 1]]
    >>> W, Wx = thin_plate_weights(g, [[0.5, 0.5]])
    >>> bool(np.isclose(W @ np.array([0.0, 1.0, 0.0, 1.0]), 0.5)), bool(np.isclose(Wx @ np.array([0.0, 1.0, 0.0, 1.0]), 1.0))
    (True, True)
    """
    g = _points(grids_xy, "grids", 2)
    p = _points(points_xy, "points", 2)
    n = g.shape[0]
    if n < 3:
        raise ValueError(f"grids: a surface spline needs at least three grids, got {n}")
    # Centre and scale so the kernel matrix is well conditioned whatever the unit.
    c = g.mean(axis=0)
    L = float(np.abs(g - c).max())
    if L == 0.0:
        raise ValueError("grids: all grids coincide")
    gs, ps = (g - c) / L, (p - c) / L
    P = np.column_stack([np.ones(n), gs])
    sv = np.linalg.svd(P, compute_uv=False)
    if sv[-1] < 1e-8 * sv[0]:
        raise ValueError("grids: the grids of a surface spline are collinear (give grids spanning an area)")
    d2 = ((gs[:, None, :] - gs[None, :, :]) ** 2).sum(-1)
    off = d2 + np.eye(n)
    if np.any(off < 1e-20):
        i, j = np.argwhere(np.triu(off < 1e-20, 1))[0]
        raise ValueError(f"grids: grids {i} and {j} coincide in the planform")
    A = np.zeros((n + 3, n + 3))
    A[:n, :n] = _r2logr2(d2)
    A[:n, n:] = P
    A[n:, :n] = P.T
    # Rows of [F; a] per unit grid value: the first n columns of A^-1.
    C = np.linalg.solve(A, np.vstack([np.eye(n), np.zeros((3, n))]))
    F, a = C[:n], C[n:]
    dx = ps[:, None, 0] - gs[None, :, 0]
    e2 = dx**2 + (ps[:, None, 1] - gs[None, :, 1]) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        dker = np.where(e2 > 0.0, 2.0 * dx * (np.log(np.where(e2 > 0.0, e2, 1.0)) + 1.0), 0.0)
    W = _r2logr2(e2) @ F + np.column_stack([np.ones(p.shape[0]), ps]) @ a
    W_x = (dker @ F + a[1][None, :]) / L
    return W, W_x


def surface_spline(grids_xyz, lattice) -> SplineMatrices:
    """Infinite-plate spline from the grids' T3 translations to the boxes.

    Parameters
    ----------
    grids_xyz : array_like (n_s, 3)
        Grid coordinates; the spline uses their planform ``(x, y)``.
    lattice : app.numerics.dlm.Lattice

    Returns
    -------
    SplineMatrices
        One column per grid (its T3 DOF).
    """
    g = _points(grids_xyz, "grids", 2)
    pk = lattice.doublet_points[:, :2]
    pj = lattice.downwash_points[:, :2]
    Wk, _ = thin_plate_weights(g, pk)
    Wj, Wx = thin_plate_weights(g, pj)
    return SplineMatrices(Wk, Wj, Wx)


def _beam_axis(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a0 = g[0, :2]
    chord = g[-1, :2] - a0
    L = float(np.linalg.norm(chord))
    if L == 0.0:
        raise ValueError("grids: the first and last grids of a beam spline coincide in the planform")
    e = chord / L
    rel = g[:, :2] - a0
    s = rel @ e
    off = rel[:, 0] * e[1] - rel[:, 1] * e[0]
    if np.abs(off).max() > 1e-6 * L:
        raise ValueError("grids: the grids of a beam spline must lie on one straight axis in the planform")
    if np.any(np.diff(s) <= 1e-12 * L):
        raise ValueError("grids: the grids of a beam spline must be ordered along the axis, without repeats")
    return a0, e, s


def _beam_rows(points: np.ndarray, a0, e, s_g) -> tuple[np.ndarray, np.ndarray]:
    """Rows for z and dz/dx at ``points`` on columns [T3, R1, R2] per grid."""
    n_g = s_g.size
    rel = points[:, :2] - a0
    s = rel @ e
    d = rel - s[:, None] * e
    arm = e[0] * d[:, 1] - e[1] * d[:, 0]  # (e x d)_z
    # Per grid: w = T3, dw/ds = (r x e)_z = R1 e_y - R2 e_x, t = R1 e_x + R2 e_y.
    slope_of = np.array([0.0, e[1], -e[0]])
    twist_of = np.array([0.0, e[0], e[1]])
    w_of = np.array([1.0, 0.0, 0.0])
    n_p = points.shape[0]
    Zw = np.zeros((n_p, n_g, 3))   # w(s)
    Zw1 = np.zeros((n_p, n_g, 3))  # dw/ds
    Zt = np.zeros((n_p, n_g, 3))   # t(s)
    Zt1 = np.zeros((n_p, n_g, 3))  # dt/ds
    seg = np.clip(np.searchsorted(s_g, s, side="right") - 1, 0, n_g - 2)
    for p in range(n_p):
        i = seg[p]
        s1, s2 = s_g[i], s_g[i + 1]
        h = s2 - s1
        if s[p] < s1 or s[p] > s2:
            # Beyond the end grids: linear continuation with the end slope, constant twist.
            j = 0 if s[p] < s1 else n_g - 1
            ds = s[p] - s_g[j]
            Zw[p, j] = w_of + ds * slope_of
            Zw1[p, j] = slope_of
            Zt[p, j] = twist_of
            continue
        xi = (s[p] - s1) / h
        H = np.array([1 - 3 * xi**2 + 2 * xi**3, h * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3, h * (-(xi**2) + xi**3)])
        dH = np.array([-6 * xi + 6 * xi**2, h * (1 - 4 * xi + 3 * xi**2), 6 * xi - 6 * xi**2, h * (-2 * xi + 3 * xi**2)]) / h
        Zw[p, i] = H[0] * w_of + H[1] * slope_of
        Zw[p, i + 1] = H[2] * w_of + H[3] * slope_of
        Zw1[p, i] = dH[0] * w_of + dH[1] * slope_of
        Zw1[p, i + 1] = dH[2] * w_of + dH[3] * slope_of
        Zt[p, i] = (1 - xi) * twist_of
        Zt[p, i + 1] = xi * twist_of
        Zt1[p, i] = -twist_of / h
        Zt1[p, i + 1] = twist_of / h
    Z = Zw + arm[:, None, None] * Zt
    # d/dx of s is e_x, of (e x d)_z is -e_y.
    Zx = e[0] * (Zw1 + arm[:, None, None] * Zt1) - e[1] * Zt
    return Z.reshape(n_p, 3 * n_g), Zx.reshape(n_p, 3 * n_g)


def beam_spline(grids_xyz, lattice) -> SplineMatrices:
    """SPLINE2-like beam spline from (T3, R1, R2) of axis grids to the boxes.

    Parameters
    ----------
    grids_xyz : array_like (n_g, 3)
        Grid coordinates on a straight axis in the planform, ordered along
        it (at least two grids).
    lattice : app.numerics.dlm.Lattice

    Returns
    -------
    SplineMatrices
        Columns ``3 i + (0, 1, 2)`` are grid ``i``'s T3, R1 and R2.

    Raises
    ------
    ValueError
        If fewer than two grids, off one axis, or not ordered along it.
    """
    g = _points(grids_xyz, "grids", 2)
    if g.shape[0] < 2:
        raise ValueError(f"grids: a beam spline needs at least two grids, got {g.shape[0]}")
    a0, e, s_g = _beam_axis(g)
    Gk, _ = _beam_rows(lattice.doublet_points, a0, e, s_g)
    Gj, Gx = _beam_rows(lattice.downwash_points, a0, e, s_g)
    return SplineMatrices(Gk, Gj, Gx)
