"""Element matrices for the generated FE meshes: a flat 4-node shell and a trilinear brick.

Conventions
-----------
SI units throughout (m, N, kg, Pa).  Shell node DOFs are ordered
``(u, v, w, theta_x, theta_y, theta_z)``: translations along and right-hand
rotations about the element's local axes ``x, y`` (in the plane) and ``z``
(normal).  A point at height ``z`` above the mid-surface moves by
``theta x (0, 0, z)``, i.e. ``u = z theta_y`` and ``v = -z theta_x``, so the
Mindlin strains are::

    kappa = (d theta_y/dx, -d theta_x/dy, d theta_y/dy - d theta_x/dx)
    gamma = (dw/dx + theta_y, dw/dy - theta_x)

Brick node DOFs are ``(u_x, u_y, u_z)``; node order is the usual hex8 one
(bottom face counter-clockwise, then the top face above it).

The shell is the classical flat facet of a NASTRAN CQUAD4 model: bilinear
membrane (Q4), bilinear Mindlin plate with 2x2 Gauss integration whose
transverse shear stiffness is scaled by ``t^2 / (t^2 + 0.1 h^2)`` (``h`` the
longest element side) against shear locking, and a Hughes-Brezzi drilling
penalty ``gamma_d (theta_z - omega)^2`` with ``omega = (dv/dx - du/dy)/2``,
which ties the drilling rotation to the in-plane rotation of the membrane
field and therefore leaves every rigid-body motion free of strain energy.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "hex8_stiffness",
    "shell_frame",
    "shell_q4_stiffness",
]

_G2 = np.array([-1.0, 1.0]) / np.sqrt(3.0)
#: Drilling penalty ``gamma_d`` as a fraction of the membrane shear stiffness ``G t``.
DRILL_FRACTION = 1e-3
#: Transverse shear correction factor of the Mindlin plate.
SHEAR_FACTOR = 5.0 / 6.0


def _q4(xy: np.ndarray, xi: float, eta: float):
    """Shape functions, Cartesian derivatives ``(2, 4)``, Jacobian and its determinant."""
    N = 0.25 * np.array([(1 - xi) * (1 - eta), (1 + xi) * (1 - eta),
                         (1 + xi) * (1 + eta), (1 - xi) * (1 + eta)])
    dN = 0.25 * np.array([[-(1 - eta), (1 - eta), (1 + eta), -(1 + eta)],
                          [-(1 - xi), -(1 + xi), (1 + xi), (1 - xi)]])
    J = dN @ xy
    det = float(np.linalg.det(J))
    if not det > 0:
        raise ValueError("xy: element is degenerate or its nodes are not counter-clockwise")
    return N, np.linalg.solve(J, dN), J, det


def _check_material(E: float, nu: float) -> None:
    if not (np.isfinite(E) and E > 0):
        raise ValueError(f"E: must be positive, got {E!r}")
    if not (np.isfinite(nu) and -1.0 < nu < 0.5):
        raise ValueError(f"nu: must be in (-1, 0.5), got {nu!r}")


def _shear_B(xy: np.ndarray, xi: float, eta: float) -> np.ndarray:
    """Cartesian transverse shear strains ``(gamma_xz, gamma_yz)`` of the displacement field."""
    N, d, _, _ = _q4(xy, xi, eta)
    a = 6 * np.arange(4)
    Bs = np.zeros((2, 24))
    Bs[0, a + 2] = d[0]
    Bs[0, a + 4] = N
    Bs[1, a + 2] = d[1]
    Bs[1, a + 3] = -N
    return Bs


def shell_q4_stiffness(xy, E: float, nu: float, t: float, *, drill: float = DRILL_FRACTION,
                       shear: str = "mitc4") -> np.ndarray:
    """Local stiffness of a flat 4-node Mindlin shell element.

    Parameters
    ----------
    xy : array_like, shape (4, 2)
        In-plane node coordinates [m] in the element's local frame,
        counter-clockwise about the local ``z`` axis.
    E : float
        Young's modulus [Pa].
    nu : float
        Poisson's ratio.
    t : float
        Thickness [m].
    drill : float
        Drilling penalty ``gamma_d / (G t)``.
    shear : {"mitc4", "scaled"}
        Transverse shear treatment, both integrated with 2x2 Gauss points.
        ``"mitc4"`` (default): the shear strains are interpolated from the
        edge midpoints (Bathe-Dvorkin assumed natural strains), which does not
        lock.  ``"scaled"``: the plain bilinear strains with the shear
        stiffness scaled by ``t^2 / (t^2 + 0.1 h^2)``, ``h`` the longest side;
        its parasitic shear still makes thin plates about
        ``1 + 0.29 / 0.1 ~ 3.9`` times too stiff in bending when ``h >> t``
        (the bending-stiffness ratio ``kappa G (1 - nu^2) / E h^2 / t^2``
        over the scaling), so it is kept for comparison only.

    Returns
    -------
    ndarray, shape (24, 24)
        Symmetric positive semi-definite stiffness in local DOFs
        ``(u, v, w, theta_x, theta_y, theta_z)`` per node; its null space is
        exactly the six rigid-body motions.

    Examples
    --------
    >>> k = shell_q4_stiffness([[0, 0], [1, 0], [1, 1], [0, 1]], 70e9, 0.3, 0.01)
    >>> int(np.sum(np.linalg.eigvalsh(k) < 1e-9 * np.abs(k).max()))
    6
    """
    xy = np.asarray(xy, dtype=np.float64)
    if xy.shape != (4, 2) or not np.all(np.isfinite(xy)):
        raise ValueError(f"xy: expected finite (4, 2) coordinates, got shape {xy.shape}")
    _check_material(E, nu)
    if not (np.isfinite(t) and t > 0):
        raise ValueError(f"t: must be positive, got {t!r}")
    if shear not in ("mitc4", "scaled"):
        raise ValueError(f"shear: expected 'mitc4' or 'scaled', got {shear!r}")
    G = E / (2.0 * (1.0 + nu))
    plane = np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]]) / (1.0 - nu**2)
    Dm = E * t * plane
    Db = E * t**3 / 12.0 * plane
    ds = SHEAR_FACTOR * G * t
    if shear == "scaled":
        h = float(np.max(np.linalg.norm(xy - np.roll(xy, 1, axis=0), axis=1)))
        ds *= t**2 / (t**2 + 0.1 * h**2)
    else:
        # covariant components gamma_xi = J[0] . gamma, gamma_eta = J[1] . gamma
        # at the tying points: gamma_xi at (0, -1), (0, 1); gamma_eta at (-1, 0), (1, 0)
        tie = [(_q4(xy, *p)[2] @ _shear_B(xy, *p))[c]
               for p, c in (((0.0, -1.0), 0), ((0.0, 1.0), 0), ((-1.0, 0.0), 1), ((1.0, 0.0), 1))]
    gd = drill * G * t
    K = np.zeros((24, 24))
    a = 6 * np.arange(4)
    for xi in _G2:
        for eta in _G2:
            N, d, J, det = _q4(xy, xi, eta)
            Bm = np.zeros((3, 24))
            Bm[0, a] = d[0]
            Bm[1, a + 1] = d[1]
            Bm[2, a] = d[1]
            Bm[2, a + 1] = d[0]
            Bb = np.zeros((3, 24))
            Bb[0, a + 4] = d[0]
            Bb[1, a + 3] = -d[1]
            Bb[2, a + 4] = d[1]
            Bb[2, a + 3] = -d[0]
            if shear == "scaled":
                Bs = _shear_B(xy, xi, eta)
            else:
                nat = np.array([0.5 * (1 - eta) * tie[0] + 0.5 * (1 + eta) * tie[1],
                                0.5 * (1 - xi) * tie[2] + 0.5 * (1 + xi) * tie[3]])
                Bs = np.linalg.solve(J, nat)
            Bd = np.zeros(24)
            Bd[a + 5] = N
            Bd[a + 1] = -0.5 * d[0]
            Bd[a] = 0.5 * d[1]
            K += det * (Bm.T @ Dm @ Bm + Bb.T @ Db @ Bb + ds * Bs.T @ Bs + gd * np.outer(Bd, Bd))
    return 0.5 * (K + K.T)


def shell_frame(X) -> tuple[np.ndarray, np.ndarray]:
    """Local frame and in-plane coordinates of a flat quad given in 3-D.

    Parameters
    ----------
    X : array_like, shape (4, 3)
        Global node coordinates [m].

    Returns
    -------
    T : ndarray, shape (3, 3)
        Rows are the local unit axes ``x`` (from node 1 to node 2), ``y`` and
        ``z`` (normal, ``(X3 - X1) x (X4 - X2)`` direction) in global
        components, so ``v_local = T @ v_global``.
    xy : ndarray, shape (4, 2)
        Node coordinates in the local plane, origin at the centroid.

    Raises
    ------
    ValueError
        If the quad is degenerate or warped (out-of-plane offset above
        ``1e-6`` of its size), which a flat element cannot represent.
    """
    X = np.asarray(X, dtype=np.float64)
    if X.shape != (4, 3):
        raise ValueError(f"X: expected shape (4, 3), got {X.shape}")
    n = np.cross(X[2] - X[0], X[3] - X[1])
    if not np.linalg.norm(n) > 0:
        raise ValueError("X: degenerate quad")
    e3 = n / np.linalg.norm(n)
    e1 = X[1] - X[0]
    e1 = e1 - (e1 @ e3) * e3
    e1 /= np.linalg.norm(e1)
    T = np.array([e1, np.cross(e3, e1), e3])
    local = (X - X.mean(axis=0)) @ T.T
    size = float(np.max(np.abs(local[:, :2])))
    if np.max(np.abs(local[:, 2])) > 1e-6 * size:
        raise ValueError("X: quad is warped; a flat shell element needs coplanar nodes")
    return T, local[:, :2]


_HEX_XI = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                    [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=np.float64)


def hex8_stiffness(xyz, E: float, nu: float) -> np.ndarray:
    """Stiffness of a trilinear 8-node brick, 2x2x2 Gauss (full integration).

    Parameters
    ----------
    xyz : array_like, shape (8, 3)
        Node coordinates [m] in hex8 order.
    E : float
        Young's modulus [Pa].
    nu : float
        Poisson's ratio.

    Returns
    -------
    ndarray, shape (24, 24)
        Symmetric positive semi-definite stiffness, DOFs ``(u_x, u_y, u_z)``
        per node; its null space is exactly the six rigid-body motions.

    Examples
    --------
    >>> k = hex8_stiffness(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
    ...                              [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]), 1.0, 0.25)
    >>> int(np.sum(np.linalg.eigvalsh(k) < 1e-9))
    6
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.shape != (8, 3) or not np.all(np.isfinite(xyz)):
        raise ValueError(f"xyz: expected finite (8, 3) coordinates, got shape {xyz.shape}")
    _check_material(E, nu)
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    mu = E / (2 * (1 + nu))
    D = np.zeros((6, 6))
    D[:3, :3] = lam
    D[np.arange(3), np.arange(3)] += 2 * mu
    D[np.arange(3, 6), np.arange(3, 6)] = mu
    K = np.zeros((24, 24))
    for gx in _G2:
        for gy in _G2:
            for gz in _G2:
                g = np.array([gx, gy, gz])
                f = 1.0 + _HEX_XI * g  # (8, 3): factors (1 + xi_a g) per direction
                dN = 0.125 * np.stack([
                    _HEX_XI[:, 0] * f[:, 1] * f[:, 2],
                    f[:, 0] * _HEX_XI[:, 1] * f[:, 2],
                    f[:, 0] * f[:, 1] * _HEX_XI[:, 2],
                ])
                J = dN @ xyz
                det = float(np.linalg.det(J))
                if not det > 0:
                    raise ValueError("xyz: element is degenerate or inverted")
                d = np.linalg.solve(J, dN)
                B = np.zeros((6, 24))
                for i in range(3):
                    B[i, i::3] = d[i]
                # engineering shear strains gamma_yz, gamma_xz, gamma_xy
                B[3, 1::3], B[3, 2::3] = d[2], d[1]
                B[4, 0::3], B[4, 2::3] = d[2], d[0]
                B[5, 0::3], B[5, 1::3] = d[1], d[0]
                K += det * B.T @ D @ B
    return 0.5 * (K + K.T)
