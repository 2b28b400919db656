"""Generated FE meshes: element null spaces, patch tests and closed-form frequencies."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from app.examples.meshes import BRICK_SIZES, SHELL_SIZES, assemble, hex_brick, mesh_model, shell_tube
from app.examples.meshes_elements import hex8_stiffness, shell_frame, shell_q4_stiffness
from app.numerics.fm import direct_modes

E, NU, RHO = 70e9, 0.33, 2700.0
# a distorted quad, counter-clockwise
QUAD = np.array([[0.0, 0.0], [1.2, 0.1], [1.0, 0.9], [-0.1, 0.8]])
# MacNeal-Harder membrane/plate patch: 4 outer corners and 4 interior nodes
PATCH_XY = np.array([[0.0, 0.0], [0.24, 0.0], [0.24, 0.12], [0.0, 0.12],
                     [0.04, 0.02], [0.18, 0.03], [0.16, 0.08], [0.08, 0.08]])
PATCH_CONN = [[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7], [4, 5, 6, 7]]


def _n_zero(k: np.ndarray, rtol: float = 1e-9) -> int:
    ev = np.linalg.eigvalsh(k)
    assert ev.min() > -rtol * ev.max()  # positive semi-definite
    return int(np.sum(ev < rtol * ev.max()))


def _rigid_motions(X: np.ndarray, dof_per_node: int) -> np.ndarray:
    """Six rigid-body displacement fields (columns) at nodes X."""
    out = []
    for axis in np.eye(3):
        u = np.zeros((len(X), dof_per_node))
        u[:, :3] = axis
        out.append(u.ravel())
    for axis in np.eye(3):
        u = np.zeros((len(X), dof_per_node))
        u[:, :3] = np.cross(axis, X - X.mean(axis=0))
        if dof_per_node == 6:
            u[:, 3:] = axis
        out.append(u.ravel())
    return np.array(out).T


@pytest.mark.parametrize("shear", ["mitc4", "scaled"])
def test_shell_element_null_space_is_rigid_body(shear):
    k = shell_q4_stiffness(QUAD, E, NU, 0.005, shear=shear)
    assert np.allclose(k, k.T, rtol=0, atol=1e-12 * np.abs(k).max())
    # six rigid-body modes, no spurious mechanism (the drilling penalty and
    # the assumed shear strains must not leave hourglass modes)
    assert _n_zero(k) == 6
    X = np.column_stack([QUAD, np.zeros(4)])
    R = _rigid_motions(X, 6)
    assert np.abs(k @ R).max() < 1e-9 * np.abs(k).max()


def test_rotated_shell_element_rigid_body_in_global_axes():
    # a facet in a general orientation: its rotated stiffness must still
    # annihilate rigid translations and rotations given in global axes
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    X = np.column_stack([QUAD, np.zeros(4)]) @ Q.T + [1.0, -2.0, 0.5]
    T3, xy = shell_frame(X)
    T = np.kron(np.eye(8), T3)
    kg = T.T @ shell_q4_stiffness(xy, E, NU, 0.005) @ T
    assert _n_zero(kg) == 6
    assert np.abs(kg @ _rigid_motions(X, 6)).max() < 1e-9 * np.abs(kg).max()
    # all six DOFs of a node couple once rotated (CQUAD4-like model)
    assert np.all(np.abs(kg[:6, :6]) > 1e-12 * np.abs(kg).max())


def test_shell_frame_rejects_warped_quad():
    X = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.1], [0, 1, 0]], dtype=float)
    with pytest.raises(ValueError, match="warped"):
        shell_frame(X)


def _patch_solve(K: sp.csr_matrix, exact: np.ndarray, boundary_nodes, dof_per_node: int) -> np.ndarray:
    n = K.shape[0]
    fixed = np.concatenate([dof_per_node * b + np.arange(dof_per_node) for b in boundary_nodes])
    free = np.setdiff1d(np.arange(n), fixed)
    u = exact.copy()
    u[free] = 0.0
    Kd = K.toarray()
    u[free] = np.linalg.solve(Kd[np.ix_(free, free)], -Kd[np.ix_(free, fixed)] @ exact[fixed])
    return u


def _patch_K(**kw) -> sp.csr_matrix:
    ke = np.stack([shell_q4_stiffness(PATCH_XY[c], E, NU, 0.01, **kw) for c in PATCH_CONN])
    return assemble(PATCH_CONN, 6, ke, 8, ke_index=np.arange(5))


def test_shell_membrane_patch_test():
    # linear in-plane field, drilling rotation equal to the in-plane rotation:
    # interior nodes must reproduce it exactly (constant strain)
    x, y = PATCH_XY.T
    exact = np.zeros((8, 6))
    exact[:, 0] = 1e-3 * (1.0 + 2.0 * x + 0.5 * y)
    exact[:, 1] = 1e-3 * (-1.0 + 1.5 * x - 0.7 * y)
    exact[:, 5] = 0.5e-3 * (1.5 - 0.5)  # (dv/dx - du/dy) / 2
    u = _patch_solve(_patch_K(), exact.ravel(), range(4), 6)
    assert np.allclose(u, exact.ravel(), rtol=0, atol=1e-12)


def test_shell_bending_patch_test_mitc4():
    # constant curvature with zero transverse shear: w quadratic, rotations
    # linear.  MITC4's tied shear strains are exact for this field, so the
    # interior nodes reproduce it; the plain bilinear shear does not.
    x, y = PATCH_XY.T
    exact = np.zeros((8, 6))
    exact[:, 2] = 0.5 * x**2 + 0.3 * x * y - 0.2 * y**2
    exact[:, 4] = -(x + 0.3 * y)            # theta_y = -dw/dx
    exact[:, 3] = 0.3 * x - 0.4 * y         # theta_x = dw/dy
    u = _patch_solve(_patch_K(shear="mitc4"), exact.ravel(), range(4), 6)
    assert np.allclose(u, exact.ravel(), rtol=0, atol=1e-10)
    u_scaled = _patch_solve(_patch_K(shear="scaled"), exact.ravel(), range(4), 6)
    assert not np.allclose(u_scaled, exact.ravel(), rtol=0, atol=1e-6)


def test_hex8_null_space_and_patch_test():
    cube = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                     [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float)
    rng = np.random.default_rng(5)
    X = cube + 0.1 * rng.uniform(-1, 1, cube.shape)
    k = hex8_stiffness(X, E, NU)
    assert _n_zero(k) == 6
    assert np.abs(k @ _rigid_motions(X, 3)).max() < 1e-9 * np.abs(k).max()
    # 2x2x2 patch with a displaced centre node: a linear field is reproduced
    b = hex_brick(3, size=(2.0, 2.0, 2.0))
    P = b.coords.copy()
    P[13] += [0.13, -0.08, 0.11]
    conn = np.array([[(i + dx) + 3 * ((j + dy) + 3 * (k + dz))
                      for dz in (0, 1) for dx, dy in ((0, 0), (1, 0), (1, 1), (0, 1))]
                     for k in (0, 1) for j in (0, 1) for i in (0, 1)])
    ke = np.stack([hex8_stiffness(P[c], E, NU) for c in conn])
    K = assemble(conn, 3, ke, 27, ke_index=np.arange(8))
    G = np.array([[1.0, 0.2, -0.3], [0.4, -0.5, 0.1], [0.0, 0.3, 0.7]]) * 1e-3
    exact = (P @ G.T + [1e-3, 0, -2e-3]).ravel()
    u = _patch_solve(K, exact, [i for i in range(27) if i != 13], 3)
    assert np.allclose(u, exact, rtol=0, atol=1e-14)


@pytest.mark.parametrize("make", [lambda: shell_tube(12, 5), lambda: hex_brick(4, 3, 5)])
def test_models_symmetric_psd_with_six_rigid_modes(make):
    m = make()
    K, M = m.K, m.M
    assert (abs(K - K.T)).max() <= 1e-12 * abs(K).max()
    ev = np.linalg.eigvalsh(K.toarray())
    assert ev.min() > -1e-10 * ev.max()
    # free-free: the null space of K is the six rigid-body motions
    assert int(np.sum(ev < 1e-10 * ev.max())) == m.n_rigid == 6
    R = _rigid_motions(m.coords, m.dof_per_node)
    assert abs(K @ R).max() < 1e-8 * abs(K).max()
    # lumped mass: diagonal, total = rho * volume, rotational DOFs massless
    assert M.nnz == np.count_nonzero(M.diagonal())
    d = M.diagonal().reshape(-1, m.dof_per_node)
    assert np.all(d[:, 3:] == 0)
    if m.name == "shell_tube":
        chord = 2 * np.sin(np.pi / 12)
        vol = 12 * chord * 2 * np.pi * 0.005
    else:
        vol = 1.0
    assert np.allclose(d[:, :3].sum(axis=0), RHO * vol, rtol=1e-12)


def test_tube_ring_modes_match_ring_theory():
    """Lowest elastic modes of a free-free tube: the n = 2, 3 ring modes.

    Away from the free ends the wall bends in plane strain, so the
    inextensional ring formula (Love) with ``D = E t^3 / 12 (1 - nu^2)``,
    ``omega_n = sqrt(D / rho t) / R^2 * n (n^2 - 1) / sqrt(n^2 + 1)``
    (rotary inertia neglected), is the reference.  40 flat facets around the
    circumference carry a discretization error of ~1 % at n = 2, 3; the
    tolerance is 2.5 %.
    """
    R, t = 1.0, 0.005
    m = shell_tube(40, 8, R=R, t=t)
    modes = direct_modes(m.K, m.M, 12)
    w = modes.omega_f
    assert np.all(w[:6] == 0) and w[6] > 0
    D = E * t**3 / (12 * (1 - NU**2))
    ring = lambda n: np.sqrt(D / (RHO * t)) / R**2 * n * (n * n - 1) / np.sqrt(n * n + 1)  # noqa: E731
    # modes 7-8: n = 2 uniform along the axis (degenerate pair); 11-12: n = 3
    assert w[6] == pytest.approx(w[7], rel=1e-6)
    assert w[6] == pytest.approx(ring(2), rel=0.025)
    assert w[10] == pytest.approx(ring(3), rel=0.025)
    # mode shape: radial displacement ~ cos(2 theta) around the middle ring
    ring_nodes = 4 * 40 + np.arange(40)
    theta = 2 * np.pi * np.arange(40) / 40
    phi = modes.phi_f[:, 6].reshape(-1, 6)[ring_nodes]
    ur = phi[:, 1] * np.cos(theta) + phi[:, 2] * np.sin(theta)
    basis = np.column_stack([np.cos(2 * theta), np.sin(2 * theta)])
    fit = basis @ np.linalg.lstsq(basis, ur, rcond=None)[0]
    assert np.linalg.norm(ur - fit) < 0.02 * np.linalg.norm(ur)


def test_brick_axial_mode_matches_rod_theory():
    """Free-free slender bar of bricks, nu = 0: the first axial mode.

    With ``nu = 0`` the axial motion decouples from the lateral one, so the
    lumped-mass bar of ``N`` linear elements is exact:
    ``omega = 2 c / h sin(pi / 2N)`` (``c = sqrt(E / rho)``), and within
    ``(pi / N)^2 / 24`` of the rod's ``pi c / L``.
    """
    N, L = 20, 1.0
    b = hex_brick(2, 2, N + 1, size=(0.1, 0.1, L), material=(E, 0.0, RHO))
    modes = direct_modes(b.K, b.M, 40)
    uz2 = b.M.diagonal()[2::3, None] * modes.phi_f[2::3] ** 2
    axial = np.flatnonzero((uz2.sum(axis=0) > 0.99) & (modes.omega_f > 0))[0]
    c = np.sqrt(E / RHO)
    w = modes.omega_f[axial]
    assert w == pytest.approx(2 * c / (L / N) * np.sin(np.pi / (2 * N)), rel=1e-8)
    assert w == pytest.approx(np.pi * c / L, rel=(np.pi / N) ** 2 / 24 * 1.05)


def test_preset_sizes_and_validation():
    assert {k: 6 * c * (a + 1) for k, (c, a) in SHELL_SIZES.items()} == {
        10_000: 10_080, 100_000: 99_840, 500_000: 501_120}
    assert {k: 3 * n**3 for k, n in BRICK_SIZES.items()} == {10_000: 10_125, 100_000: 98_304, 500_000: 499_125}
    assert mesh_model("brick", 9000).n == 10_125
    assert mesh_model("shell", 12_000).n == 10_080
    with pytest.raises(ValueError, match="kind"):
        mesh_model("plate", 1000)
    with pytest.raises(ValueError, match="n_circ"):
        shell_tube(2, 4)
    with pytest.raises(ValueError, match="ny"):
        hex_brick(3, 1)
    with pytest.raises(ValueError, match="t"):
        shell_tube(8, 2, t=-1.0)
    with pytest.raises(ValueError, match="nu"):
        hex8_stiffness(np.zeros((8, 3)), 1.0, 0.5)
