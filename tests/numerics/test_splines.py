"""Surface and beam splines: rigid motions, interpolation, force and moment transfer."""

from __future__ import annotations

import numpy as np
import pytest

from app.numerics.dlm import Panel, build_lattice
from app.numerics.splines import beam_spline, surface_spline, thin_plate_weights


def _wing(n_span=6, n_chord=4, sweep=0.3):
    # Swept, tapered: box points do not sit on any grid line.
    return build_lattice([Panel((0.0, 0.0, 0.0), 1.2, (sweep, 3.0, 0.0), 0.7, n_span=n_span, n_chord=n_chord)])


def _plate_grids(nx, ny, x0=-0.2, x1=1.6, y0=0.0, y1=3.2):
    x, y = np.meshgrid(np.linspace(x0, x1, nx), np.linspace(y0, y1, ny), indexing="ij")
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


# Rigid motions z = c0 + cx x + cy y: heave, pitch (nose-up about x = 0.4), roll about the x axis.
RIGID = {"heave": (1.0, 0.0, 0.0), "pitch": (0.4, -1.0, 0.0), "roll": (0.0, 0.0, 0.5)}


@pytest.mark.parametrize("motion", sorted(RIGID))
def test_surface_spline_reproduces_rigid_motion_exactly(motion):
    c0, cx, cy = RIGID[motion]
    lat = _wing()
    g = _plate_grids(4, 5) + np.array([0.0, 0.0, 0.0])
    g[:, :2] += 0.05 * np.sin(7 * g[:, :2])  # irregular grid
    sp = surface_spline(g, lat)
    u = c0 + cx * g[:, 0] + cy * g[:, 1]
    for G, pts in ((sp.G_k, lat.doublet_points), (sp.G_j, lat.downwash_points)):
        assert np.allclose(G @ u, c0 + cx * pts[:, 0] + cy * pts[:, 1], atol=1e-10)
    assert np.allclose(sp.G_x @ u, cx, atol=1e-10)


def test_surface_spline_passes_through_the_grid_values():
    rng = np.random.default_rng(3)
    g = rng.uniform(0.0, 2.0, (12, 2))
    w = rng.standard_normal(12)
    W, _ = thin_plate_weights(g, g)
    assert np.allclose(W @ w, w, atol=1e-9)


def test_surface_spline_interpolation_of_a_smooth_field_converges():
    lat = _wing()
    f = lambda x, y: np.sin(1.3 * x + 0.4) * np.cos(0.7 * y)  # noqa: E731
    fx = lambda x, y: 1.3 * np.cos(1.3 * x + 0.4) * np.cos(0.7 * y)  # noqa: E731
    errs, errs_x = [], []
    pj = lat.downwash_points
    for n in (4, 8, 16):
        g = _plate_grids(n, 2 * n)
        sp = surface_spline(g, lat)
        u = f(g[:, 0], g[:, 1])
        errs.append(np.abs(sp.G_j @ u - f(pj[:, 0], pj[:, 1])).max())
        errs_x.append(np.abs(sp.G_x @ u - fx(pj[:, 0], pj[:, 1])).max())
    # Each doubling of the grid density cuts the error by more than half (second order or better).
    assert errs[1] < 0.5 * errs[0] and errs[2] < 0.5 * errs[1], errs
    assert errs_x[2] < 0.6 * errs_x[1] < 0.36 * errs_x[0], errs_x
    assert errs[2] < 2e-3


def _beam_grids(n=5, x_ea=0.45, y1=3.0):
    y = np.linspace(0.0, y1, n)
    return np.column_stack([np.full(n, x_ea), y, np.zeros(n)])


def _rigid_beam_dofs(g, c0, cx, cy):
    # z = c0 + cx x + cy y: T3 = z at the grid, R1 = dz/dy, R2 = -dz/dx.
    u = np.zeros((g.shape[0], 3))
    u[:, 0] = c0 + cx * g[:, 0] + cy * g[:, 1]
    u[:, 1] = cy
    u[:, 2] = -cx
    return u.ravel()


@pytest.mark.parametrize("motion", sorted(RIGID))
@pytest.mark.parametrize("swept_axis", [False, True])
def test_beam_spline_reproduces_rigid_motion_exactly(motion, swept_axis):
    c0, cx, cy = RIGID[motion]
    lat = _wing()
    g = _beam_grids()
    if swept_axis:
        g[:, 0] += 0.1 * g[:, 1]
    sp = beam_spline(g[:4], lat)  # the tip boxes lie beyond the last grid: extrapolated
    u = _rigid_beam_dofs(g[:4], c0, cx, cy)
    for G, pts in ((sp.G_k, lat.doublet_points), (sp.G_j, lat.downwash_points)):
        assert np.allclose(G @ u, c0 + cx * pts[:, 0] + cy * pts[:, 1], atol=1e-10)
    assert np.allclose(sp.G_x @ u, cx, atol=1e-10)


def test_beam_spline_bending_is_cubic_and_twist_linear_along_the_axis():
    lat = _wing()
    g = _beam_grids(n=3)
    x_ea = g[0, 0]
    # w(y) = y^3 - y (a cubic on each element is reproduced), twist t(y) = 0.2 + 0.1 y (linear).
    w = g[:, 1] ** 3 - g[:, 1]
    dw = 3 * g[:, 1] ** 2 - 1
    t = 0.2 + 0.1 * g[:, 1]
    # Piecewise cubic Hermite of a global cubic is exact only if the cubic fits each element: it does.
    u = np.column_stack([w, dw, t]).ravel()
    sp = beam_spline(g, lat)
    pj = lat.downwash_points
    y, x = pj[:, 1], pj[:, 0]
    inside = y <= g[-1, 1]
    exact = (y**3 - y) - (0.2 + 0.1 * y) * (x - x_ea)
    assert np.allclose((sp.G_j @ u)[inside], exact[inside], atol=1e-12)
    assert np.allclose((sp.G_x @ u)[inside], -(0.2 + 0.1 * y[inside]), atol=1e-12)


@pytest.mark.parametrize("kind", ["surface", "beam"])
def test_force_transpose_conserves_total_force_and_moment(kind):
    lat = _wing()
    rng = np.random.default_rng(7)
    f = rng.standard_normal(lat.n)  # box forces along +z at the 1/4-chord points
    pk = lat.doublet_points
    if kind == "surface":
        g = _plate_grids(4, 5)
        F = surface_spline(g, lat).G_k.T @ f
        Fz, Mx, My = F.sum(), (F * g[:, 1]).sum(), -(F * g[:, 0]).sum()
    else:
        g = _beam_grids()
        F = (beam_spline(g, lat).G_k.T @ f).reshape(-1, 3)
        # Grid loads: force Fz, moments about x (R1) and y (R2) at each grid.
        Fz = F[:, 0].sum()
        Mx = (F[:, 0] * g[:, 1]).sum() + F[:, 1].sum()
        My = -(F[:, 0] * g[:, 0]).sum() + F[:, 2].sum()
    assert np.isclose(Fz, f.sum(), rtol=1e-10)
    assert np.isclose(Mx, (f * pk[:, 1]).sum(), rtol=1e-10)
    assert np.isclose(My, -(f * pk[:, 0]).sum(), rtol=1e-10)


def test_bad_spline_grids_are_refused():
    lat = _wing()
    with pytest.raises(ValueError, match="collinear"):
        surface_spline(_beam_grids(), lat)
    with pytest.raises(ValueError, match="at least three"):
        surface_spline(_plate_grids(2, 1), lat)
    with pytest.raises(ValueError, match="coincide"):
        surface_spline(np.vstack([_plate_grids(3, 3), _plate_grids(3, 3)[:1]]), lat)
    with pytest.raises(ValueError, match="straight axis"):
        beam_spline(_plate_grids(2, 3), lat)
    with pytest.raises(ValueError, match="ordered"):
        beam_spline(_beam_grids()[[0, 2, 1, 3, 4]], lat)
    with pytest.raises(ValueError, match="at least two"):
        beam_spline(_beam_grids()[:1], lat)


def test_modal_gaf_on_splined_modes_is_the_eq12_projection_of_the_physical_table():
    from app.numerics.aeroelastic import project_gaf
    from app.numerics.dlm import ControlSurface, pressure_aic, spline_gaf

    pan = Panel((0.0, 0.0, 0.0), 1.2, (0.3, 3.0, 0.0), 0.7, n_span=6, n_chord=4)
    lat = build_lattice([pan], [ControlSurface("aileron", (3, 7, 11), ((0.9, 0.0, 0.0), (1.1, 1.5, 0.0)))])
    g = _beam_grids()
    sp = beam_spline(g, lat)
    k, b = [0.0, 0.3, 0.9], 0.6
    Qjj = pressure_aic(lat, 0.4, k, b)
    Q_phys = spline_gaf(lat, Qjj, k, b, sp, np.eye(sp.G_k.shape[1]))
    phi = np.random.default_rng(1).standard_normal((sp.G_k.shape[1], 4))
    Q_b = spline_gaf(lat, Qjj, k, b, sp, phi)
    assert Q_b.shape == (3, 4, 5) and Q_phys.shape == (3, 15, 16)
    assert np.allclose(Q_b, project_gaf(phi, Q_phys, 15), rtol=1e-10, atol=1e-12 * np.abs(Q_b).max())
    with pytest.raises(ValueError, match="phi"):
        spline_gaf(lat, Qjj, k, b, sp, phi[:-1])
