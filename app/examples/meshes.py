"""Realistic FE test structures: a closed cylindrical shell tube and a solid brick.

Both are free-free (six rigid-body modes) with lumped masses, and are meant
for the build benchmarks, where the plate grillage of
:mod:`app.examples.lattice` is too easy for a sparse factorization:

* :func:`shell_tube` - a closed aluminium tube (R = 1 m, L = 2 pi R,
  t = 5 mm) of flat 4-node shell elements
  (:func:`app.examples.meshes_elements.shell_q4_stiffness`), each rotated
  into global axes so that all six DOFs per node couple, as in a NASTRAN
  CQUAD4 model.  The mass is translational only (zero rotational inertia),
  so ``M`` is singular, as with CONM2-only models.
* :func:`hex_brick` - a trilinear hex8 elasticity block, 3 DOFs per node,
  the worst case for fill-in.

:data:`SHELL_SIZES` and :data:`BRICK_SIZES` give the benchmark sizes
(about 10^4, 10^5 and 5 x 10^5 DOFs).  Each model carries a suggested
variation site: two DOFs between which a strut (scalar spring) may be added.

Global DOF ``dof_per_node * node + i``; node numbering is given with each
generator.  SI units.

Examples
--------
>>> tube = shell_tube(12, 6)
>>> tube.n, tube.dof_per_node
(504, 6)
>>> brick = hex_brick(3)
>>> brick.n
81
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from app.examples.meshes_elements import hex8_stiffness, shell_frame, shell_q4_stiffness

__all__ = [
    "BRICK_SIZES",
    "SHELL_SIZES",
    "MeshModel",
    "assemble",
    "hex_brick",
    "mesh_model",
    "shell_tube",
]

#: Aluminium: Young's modulus [Pa], Poisson's ratio, density [kg/m^3].
ALUMINIUM = (70e9, 0.33, 2700.0)
#: ``(n_circ, n_axial)`` shell tube sizes by nominal DOF count
#: (10,080, 99,840 and 501,120 DOFs).
SHELL_SIZES = {10_000: (40, 41), 100_000: (128, 129), 500_000: (288, 289)}
#: Nodes per side of the brick by nominal DOF count (10,125, 98,304, 499,125 DOFs).
BRICK_SIZES = {10_000: 15, 100_000: 32, 500_000: 55}
#: COO entries assembled per chunk (bounds the assembly's transient memory).
_CHUNK = 8_000_000


@dataclass(frozen=True, eq=False)
class MeshModel:
    """A generated FE model.

    Attributes
    ----------
    K, M : scipy.sparse.csr_matrix, shape (n, n)
        Symmetric positive semi-definite stiffness [N/m, N, N m] and lumped
        (diagonal) mass [kg]; rotational DOFs carry no mass.
    coords : ndarray, shape (n_nodes, 3)
        Node coordinates [m].
    dof_per_node : int
        6 for the shell, 3 for the brick.
    name : str
        ``"shell_tube"`` or ``"hex_brick"``.
    strut_dofs : tuple of int
        Two translational DOFs suggested as a variation site (a strut, i.e. a
        scalar spring between them, that is absent from ``K``).
    n_rigid : int
        Number of rigid-body modes (6: free-free).
    """

    K: sp.csr_matrix
    M: sp.csr_matrix
    coords: np.ndarray
    dof_per_node: int
    name: str
    strut_dofs: tuple[int, int]
    n_rigid: int = 6

    @property
    def n(self) -> int:
        """Number of DOFs."""
        return int(self.K.shape[0])


def _tree_sum(parts: list[sp.csr_matrix]) -> sp.csr_matrix:
    # pairwise sums: each entry is copied O(log(#parts)) times, not O(#parts)
    while len(parts) > 1:
        parts = [parts[i] + parts[i + 1] if i + 1 < len(parts) else parts[i]
                 for i in range(0, len(parts), 2)]
    return parts[0]


def assemble(conn, dof_per_node: int, ke, n_nodes: int, ke_index=None) -> sp.csr_matrix:
    """Assemble element matrices into a global sparse matrix.

    Parameters
    ----------
    conn : array_like of int, shape (n_el, nen)
        Element connectivity (0-based node numbers).
    dof_per_node : int
        DOFs per node; element DOF ``dof_per_node * a + i`` is global DOF
        ``dof_per_node * conn[e, a] + i``.
    ke : ndarray, shape (nd, nd) or (n_types, nd, nd)
        One element matrix shared by all elements, or a stack of them.
    n_nodes : int
        Number of nodes.
    ke_index : array_like of int, shape (n_el,), optional
        Which matrix of the stack each element uses (required for a stack).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n_nodes * dof_per_node,) * 2
        Sum of the element contributions, duplicates summed.

    Examples
    --------
    >>> k = np.array([[1.0, -1.0], [-1.0, 1.0]])
    >>> assemble([[0, 1], [1, 2]], 1, k, 3).toarray()[1].tolist()
    [-1.0, 2.0, -1.0]
    """
    conn = np.asarray(conn, dtype=np.int64)
    ke = np.asarray(ke, dtype=np.float64)
    n_el, nen = conn.shape
    nd = nen * dof_per_node
    if ke.shape[-2:] != (nd, nd):
        raise ValueError(f"ke: expected element matrices of shape ({nd}, {nd}), got {ke.shape}")
    if ke.ndim == 3:
        if ke_index is None:
            raise ValueError("ke_index: required with a stack of element matrices")
        ke_index = np.asarray(ke_index, dtype=np.int64)
    n = n_nodes * dof_per_node
    idx = np.int32 if n < 2**31 else np.int64
    dofs = (conn[:, :, None] * dof_per_node + np.arange(dof_per_node)).reshape(n_el, nd).astype(idx)
    per = max(1, _CHUNK // (nd * nd))
    parts = []
    for s in range(0, n_el, per):
        d = dofs[s:s + per]
        rows = np.repeat(d, nd, axis=1).ravel()
        cols = np.tile(d, (1, nd)).ravel()
        vals = ke[ke_index[s:s + per]] if ke.ndim == 3 else np.broadcast_to(ke, (len(d), nd, nd))
        parts.append(sp.coo_matrix((vals.ravel(), (rows, cols)), shape=(n, n)).tocsr())
    K = _tree_sum(parts)
    K.sum_duplicates()
    return K


def _lumped_mass(n_nodes: int, dof_per_node: int, node_mass: np.ndarray) -> sp.csr_matrix:
    d = np.zeros((n_nodes, dof_per_node))
    d[:, :3] = node_mass[:, None]
    return sp.diags(d.ravel()).tocsr()


def shell_tube(n_circ: int = 40, n_axial: int = 41, *, R: float = 1.0, L: float | None = None,
               t: float = 0.005, material: tuple[float, float, float] = ALUMINIUM) -> MeshModel:
    """Closed free-free cylindrical tube of flat 4-node shell elements.

    The axis is global ``x``; node ``k * n_circ + j`` sits at
    ``(k L / n_axial, R cos theta_j, R sin theta_j)``, ``theta_j = 2 pi j / n_circ``,
    with 6 DOFs ``(u_x, u_y, u_z, theta_x, theta_y, theta_z)`` in global axes.
    Each facet's local frame has ``x`` along the axis, ``y`` along the chord
    and ``z`` normal; its local stiffness is rotated into global axes.

    Parameters
    ----------
    n_circ : int
        Elements (and nodes) around the circumference, >= 3.
    n_axial : int
        Elements along the axis, >= 1 (``n_axial + 1`` node rings).
    R : float
        Radius of the nodes [m].
    L : float, optional
        Length [m]; default ``2 pi R``.
    t : float
        Wall thickness [m].
    material : (E, nu, rho)
        Young's modulus [Pa], Poisson's ratio, density [kg/m^3].

    Returns
    -------
    MeshModel
        ``n = 6 n_circ (n_axial + 1)``; lumped translational mass
        ``rho t A / 4`` per element and node (facet area ``A``), zero
        rotational inertia.  ``strut_dofs``: the ``u_y`` DOFs of the two
        diametrically opposite nodes ``theta = 0, pi`` of the middle ring.
    """
    if isinstance(n_circ, bool) or not isinstance(n_circ, (int, np.integer)) or n_circ < 3:
        raise ValueError(f"n_circ: expected an integer >= 3, got {n_circ!r}")
    if isinstance(n_axial, bool) or not isinstance(n_axial, (int, np.integer)) or n_axial < 1:
        raise ValueError(f"n_axial: expected an integer >= 1, got {n_axial!r}")
    E, nu, rho = material
    L = 2.0 * np.pi * R if L is None else float(L)
    for label, v in (("R", R), ("L", L), ("t", t), ("rho", rho)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{label}: must be positive, got {v!r}")
    theta = 2.0 * np.pi * np.arange(n_circ) / n_circ
    xs = np.linspace(0.0, L, n_axial + 1)
    coords = np.column_stack([
        np.repeat(xs, n_circ), np.tile(R * np.cos(theta), n_axial + 1), np.tile(R * np.sin(theta), n_axial + 1),
    ])
    j = np.tile(np.arange(n_circ), n_axial)
    k = np.repeat(np.arange(n_axial), n_circ)
    jn = (j + 1) % n_circ
    conn = np.column_stack([k * n_circ + j, (k + 1) * n_circ + j, (k + 1) * n_circ + jn, k * n_circ + jn])

    # every facet of a circumferential column has the same local geometry and
    # frame, so one local matrix and n_circ rotations serve all elements
    T0, xy = shell_frame(coords[conn[0]])
    k_loc = shell_q4_stiffness(xy, E, nu, t)
    ke = np.empty((n_circ, 24, 24))
    for c in range(n_circ):
        T3, _ = shell_frame(coords[conn[c]])
        T = np.kron(np.eye(8), T3)
        ke[c] = T.T @ k_loc @ T
    K = assemble(conn, 6, ke, len(coords), ke_index=j)

    d1, d2 = xy[2] - xy[0], xy[3] - xy[1]
    area = 0.5 * abs(d1[0] * d2[1] - d1[1] * d2[0])
    node_mass = np.bincount(conn.ravel(), minlength=len(coords)) * (rho * t * area / 4.0)
    M = _lumped_mass(len(coords), 6, node_mass)
    mid = (n_axial // 2) * n_circ
    strut = (6 * mid + 1, 6 * (mid + n_circ // 2) + 1)
    return MeshModel(K=K, M=M, coords=coords, dof_per_node=6, name="shell_tube", strut_dofs=strut)


def hex_brick(nx: int = 15, ny: int | None = None, nz: int | None = None, *,
              size: tuple[float, float, float] = (1.0, 1.0, 1.0),
              material: tuple[float, float, float] = ALUMINIUM) -> MeshModel:
    """Free-free rectangular block of trilinear hex8 elements.

    Node ``i + nx (j + ny k)`` sits at ``(i a, j b, k c)`` on a regular grid
    of ``nx x ny x nz`` nodes spanning ``size``; 3 DOFs per node.

    Parameters
    ----------
    nx, ny, nz : int
        Nodes per direction, >= 2 (``ny``, ``nz`` default to ``nx``: a cube).
    size : (float, float, float)
        Block dimensions [m].
    material : (E, nu, rho)
        Young's modulus [Pa], Poisson's ratio, density [kg/m^3].

    Returns
    -------
    MeshModel
        ``n = 3 nx ny nz``; lumped mass ``rho V / 8`` per element and node.
        ``strut_dofs``: the ``u_x`` DOFs of the two top corners at
        ``y = 0`` (``x = 0`` and ``x = size[0]``).
    """
    ny = nx if ny is None else ny
    nz = nx if nz is None else nz
    for label, v in (("nx", nx), ("ny", ny), ("nz", nz)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
            raise ValueError(f"{label}: expected an integer >= 2, got {v!r}")
    E, nu, rho = material
    if len(size) != 3 or not all(np.isfinite(s) and s > 0 for s in size):
        raise ValueError(f"size: expected three positive lengths, got {size!r}")
    if not (np.isfinite(rho) and rho > 0):
        raise ValueError(f"rho: must be positive, got {rho!r}")
    h = np.array(size, dtype=np.float64) / (np.array([nx, ny, nz]) - 1)
    i, jj, kk = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    node = lambda a, b, c: a + nx * (b + ny * c)  # noqa: E731
    coords = np.zeros((nx * ny * nz, 3))
    coords[node(i, jj, kk).ravel()] = np.column_stack([i.ravel(), jj.ravel(), kk.ravel()]) * h
    ei, ej, ek = (g[:-1, :-1, :-1].ravel() for g in (i, jj, kk))
    conn = np.column_stack([
        node(ei + dx, ej + dy, ek + dz)
        for dz in (0, 1) for dx, dy in ((0, 0), (1, 0), (1, 1), (0, 1))
    ])
    ke = hex8_stiffness(coords[conn[0]] - coords[conn[0, 0]], E, nu)
    K = assemble(conn, 3, ke, len(coords))
    node_mass = np.bincount(conn.ravel(), minlength=len(coords)) * (rho * float(np.prod(h)) / 8.0)
    M = _lumped_mass(len(coords), 3, node_mass)
    top = node(0, 0, nz - 1), node(nx - 1, 0, nz - 1)
    return MeshModel(K=K, M=M, coords=coords, dof_per_node=3, name="hex_brick",
                     strut_dofs=(3 * top[0], 3 * top[1]))


def mesh_model(kind: str, n_dof: int) -> MeshModel:
    """The benchmark model of ``kind`` whose size is nearest to ``n_dof``.

    Parameters
    ----------
    kind : {"shell", "brick"}
        :func:`shell_tube` (sizes :data:`SHELL_SIZES`) or :func:`hex_brick`
        (:data:`BRICK_SIZES`).
    n_dof : int
        Wanted number of DOFs, matched to the nearest preset on a log scale.

    Returns
    -------
    MeshModel
    """
    if kind not in ("shell", "brick"):
        raise ValueError(f"kind: expected 'shell' or 'brick', got {kind!r}")
    if not (isinstance(n_dof, (int, np.integer)) and n_dof > 0):
        raise ValueError(f"n_dof: expected a positive integer, got {n_dof!r}")
    sizes = SHELL_SIZES if kind == "shell" else BRICK_SIZES
    key = min(sizes, key=lambda s: abs(np.log(s / n_dof)))
    if kind == "shell":
        return shell_tube(*sizes[key])
    return hex_brick(sizes[key])
