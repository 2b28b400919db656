"""Doublet-lattice AICs against lifting-surface, strip-theory and symmetry references."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from app.numerics.dlm import (
    ControlSurface,
    Lattice,
    Panel,
    build_lattice,
    control_deflection,
    modal_gaf,
    pressure_aic,
    rigid_lift,
)
from app.numerics.theodorsen import typical_section_gaf


def _rect(half_span, n_span, n_chord, y0=0.0, chord=1.0, **kw):
    return build_lattice([Panel((0.0, y0, 0.0), chord, (0.0, half_span, 0.0), chord,
                                n_span=n_span, n_chord=n_chord, **kw)])


def test_steady_lift_slope_aspect_ratio_2_against_lifting_surface_value():
    # Published lifting-surface solutions for a flat rectangular wing of aspect
    # ratio 2 give a lift-curve slope of about 2.47 per radian.  Helmbold's
    # lifting-line formula 2 pi A / (2 + sqrt(A^2 + 4)) = 2.60 is an upper bound
    # (it runs high for low aspect ratio rectangles).
    AR, b = 2.0, 0.5
    lat = _rect(AR / 2, 40, 8)
    Q = pressure_aic(lat, 0.0, [0.0], b, symmetry="symmetric")
    cla = rigid_lift(lat, Q, [0.0], b, 0.0)[0, 0, 1].real / (AR / 2)  # S_half = AR/2 with chord 1
    assert abs(cla - 2.47) / 2.47 < 0.02
    helmbold = 2 * np.pi * AR / (2 + np.sqrt(AR**2 + 4))
    assert cla < helmbold
    # Spanwise convergence is about first order: the coarser lattice is further off.
    lat_c = _rect(AR / 2, 10, 8)
    cla_c = rigid_lift(lat_c, pressure_aic(lat_c, 0.0, [0.0], b, symmetry="symmetric"), [0.0], b, 0.0)[0, 0, 1].real
    assert abs(cla_c / (AR / 2) - 2.47) > abs(cla - 2.47)


def _graded_half_span(half, w0, growth):
    """Span edges with strips of width w0 at the root growing geometrically."""
    edges = [0.0]
    w = w0
    while edges[-1] + w < half:
        edges.append(edges[-1] + w)
        w *= growth
    edges.append(half)
    return tuple(np.asarray(edges) / half)


def _midspan_section(n_chord, k, a, b=0.5, half=33.5, w0=0.25):
    # Aspect ratio 67 (chord 1), symmetric half model: the root strip is the midspan section.
    lat = build_lattice([Panel((0.0, 0.0, 0.0), 2 * b, (0.0, half, 0.0), 2 * b,
                               span_divisions=_graded_half_span(half, w0, 1.25), n_chord=n_chord)])
    Q = pressure_aic(lat, 0.0, k, b, symmetry="symmetric")
    x_ea = b + a * b
    F = rigid_lift(lat, Q, k, b, x_ea, boxes=np.arange(n_chord)) / w0
    # Theodorsen (internal sign): q Q x = (L, -M_alpha) per unit span with h DOWN.
    return np.stack([np.stack([F[:, 0, 0], F[:, 0, 1]], -1), np.stack([-F[:, 1, 0], -F[:, 1, 1]], -1)], -2)


def test_high_aspect_ratio_midspan_section_approaches_theodorsen():
    k = np.array([0.05, 0.1, 0.3, 0.6, 1.0, 1.5])
    a, b = -0.2, 0.5
    Q = _midspan_section(8, k, a, b)
    T = typical_section_gaf(k, a, b)
    err = np.abs(Q - T) / np.abs(T)
    # With 8 chordwise boxes: lift in heave within 2 % over k = 0.05..1.5, lift in
    # pitch within 2.5 % up to k = 1 and 5 % at k = 1.5 (it converges chordwise).
    assert np.all(err[:, 0, 0] < 0.02), err[:, 0, :]
    assert np.all(err[k <= 1.0, 0, 1] < 0.025), err[:, 0, :]
    assert np.all(err[k == 1.5, 0, 1] < 0.05), err[:, 0, :]
    # Moment about the elastic axis within 2.5 % for k <= 0.1 (the residual 3-D effect at AR 67).
    assert np.all(err[k <= 0.1, 1, :] < 0.025), err[:, 1, :]
    # Oscillatory lift really depends on k: the quasi-steady value would miss by far more.
    assert abs(Q[-1, 0, 0]) > 10 * abs(Q[0, 0, 0])


def test_midspan_moment_converges_with_chordwise_refinement():
    k, a, b = np.array([1.5]), -0.2, 0.5
    T = typical_section_gaf(k, a, b)[0]
    e8 = np.abs(_midspan_section(8, k, a, b)[0] - T) / np.abs(T)
    e16 = np.abs(_midspan_section(16, k, a, b, w0=0.125)[0] - T) / np.abs(T)
    assert np.all(e16[1] < 0.65 * e8[1]), (e8, e16)
    assert np.all(e16[1] < 0.09)
    assert np.all(e16[0] < 0.03)


@pytest.mark.parametrize("symmetry, s", [("symmetric", 1.0), ("antisymmetric", -1.0)])
def test_half_model_equals_full_mirrored_model(symmetry, s):
    # A tapered, swept half wing with dihedral-free panels and its explicit
    # mirror image as one full configuration.
    half = build_lattice([Panel((0.0, 0.0, 0.0), 1.2, (0.4, 2.0, 0.0), 0.6, n_span=6, n_chord=4)])
    n = half.n
    full = Lattice(np.concatenate([half.corners, half.mirrored().corners]), np.zeros(2 * n, dtype=int))
    k, b, mach = [0.0, 0.2, 0.8], 0.6, 0.5
    Qh = pressure_aic(half, mach, k, b, symmetry=symmetry)
    Qf = pressure_aic(full, mach, k, b)
    # A motion w_L = s w_R of the image gives dcp_R = (Q_RR + s Q_RL) w_R.
    reduced = Qf[:, :n, :n] + s * Qf[:, :n, n:]
    assert np.allclose(Qh, reduced, rtol=1e-10, atol=1e-10 * np.abs(Qf).max())
    # The image matters: the half model alone differs.
    alone = pressure_aic(half, mach, k, b)
    assert np.abs(alone - Qh).max() > 1e-2 * np.abs(Qh).max()


def test_steady_symmetric_half_model_agrees_with_panelaero_vlm_symmetry():
    # PanelAero's own xz symmetry is right in the steady VLM (only its DLM part
    # is wrong): at k = 0 both reductions must agree.
    from panelaero import VLM

    half = build_lattice([Panel((0.0, 0.5, 0.0), 1.0, (0.3, 3.0, 0.0), 0.7, n_span=5, n_chord=3)])
    Qh = pressure_aic(half, 0.3, [0.0], 0.5, symmetry="symmetric")[0]
    Qp, _ = VLM.calc_Qjj(copy.deepcopy(half.aerogrid()), 0.3, xz_symmetry=True)
    assert np.allclose(Qh.real, Qp, rtol=1e-9, atol=1e-9 * np.abs(Qp).max())


def test_kernel_receives_k_over_b_and_a_copy_of_the_grid():
    # Same geometry in two length units: k = omega b / V is unit-free, so Qjj is too.
    k = [0.0, 0.5]
    lat1 = _rect(2.0, 4, 3)
    lat2 = Lattice(lat1.corners * 10.0, lat1.panel)
    Q1 = pressure_aic(lat1, 0.6, k, 0.5)
    Q2 = pressure_aic(lat2, 0.6, k, 5.0)
    assert np.allclose(Q1, Q2, rtol=1e-9, atol=1e-9 * np.abs(Q1).max())
    # Repeated calls see an unmodified lattice (the Prandtl-Glauert stretch is on a copy).
    before = lat1.corners.copy()
    again = pressure_aic(lat1, 0.6, k, 0.5)
    assert np.array_equal(lat1.corners, before) and np.allclose(again, Q1)


def test_control_surface_is_a_rigid_rotation_about_its_hinge():
    lat = _rect(2.0, 4, 4)
    # Rear quarter of the chord (chordwise index 3), hinge at x = 0.75 along +y.
    boxes = tuple(4 * i + 3 for i in range(4))
    lat = build_lattice([Panel((0.0, 0.0, 0.0), 1.0, (0.0, 2.0, 0.0), 1.0, n_span=4, n_chord=4)],
                        [ControlSurface("flap", boxes, ((0.75, 0.0, 0.0), (0.75, 2.0, 0.0)))])
    z_k, z_j, dz = control_deflection(lat, 0)
    idx = np.array(boxes)
    # Trailing edge down for a positive rotation about +y.
    assert np.allclose(z_j[idx], -(lat.downwash_points[idx, 0] - 0.75))
    assert np.allclose(z_k[idx], -(lat.doublet_points[idx, 0] - 0.75))
    assert np.allclose(dz[idx], -1.0)
    others = np.setdiff1d(np.arange(lat.n), idx)
    assert not np.any(z_k[others]) and not np.any(z_j[others]) and not np.any(dz[others])


@pytest.mark.parametrize(
    "panel, controls, match",
    [
        (dict(chord_root=0.0), (), "chord_root"),
        (dict(p4=(0.0, 0.0, 0.0)), (), "zero span"),
        (dict(p4=(0.0, -2.0, 0.0)), (), "outboard"),
        (dict(chord_tip=-0.5), (), "chord_tip"),
        (dict(n_span=10_000), (), "at most"),
        (dict(chord_divisions=(0.0, 0.6, 0.4, 1.0)), (), "increasing"),
        (dict(span_divisions=(0.1, 1.0)), (), "start at 0"),
        (dict(), (ControlSurface("f", (99,), ((0, 0, 0), (0, 1, 0))),), "controls\\[0\\].boxes"),
        (dict(), (ControlSurface("f", (0,), ((0, 0, 0), (0, 0, 0))),), "coincide"),
    ],
)
def test_bad_panels_are_refused_naming_the_field(panel, controls, match):
    base = dict(p1=(0.0, 0.0, 0.0), chord_root=1.0, p4=(0.0, 2.0, 0.0), chord_tip=1.0, n_span=2, n_chord=2)
    base.update(panel)
    with pytest.raises(ValueError, match=match):
        build_lattice([Panel(**base)], controls)


def test_bad_flow_arguments_are_refused():
    lat = _rect(2.0, 2, 2)
    with pytest.raises(ValueError, match="mach"):
        pressure_aic(lat, 1.0, [0.1], 0.5)
    with pytest.raises(ValueError, match="k:"):
        pressure_aic(lat, 0.5, [-0.1], 0.5)
    with pytest.raises(ValueError, match="b:"):
        pressure_aic(lat, 0.5, [0.1], 0.0)
    with pytest.raises(ValueError, match="symmetry"):
        pressure_aic(lat, 0.5, [0.1], 0.5, symmetry="xz")
    with pytest.raises(ValueError, match="y >= 0"):
        pressure_aic(_rect(2.0, 2, 2, y0=-1.0), 0.5, [0.1], 0.5, symmetry="symmetric")


# Simcenter Nastran 2412 SOL 145 (PKNL), pyNastran's models/aero/2_mode_flutter/0012_flutter.bdf:
# a rigid 1 m x 10 m plate (280 kg, CQUAD4 lumped mass at x = 0, 1/3, 2/3, 1 m) on heave (T3)
# and pitch (R2) springs of 1e5 at the leading-edge root, CAERO1 with 20 x 5 boxes, no symmetry,
# reference chord 1 m (k = omega b / V with b = 0.5 m), Mach 0.5.  Rows of its flutter summary:
# (density, velocity, g of mode 1, g of mode 2).
NASTRAN_LOW_DENSITY = [
    (1.79037e-02, 152.383, -1.14076e-02, -6.25910e-03),
    (1.89409e-02, 152.037, -1.20344e-02, -6.60022e-03),
    (4.03307e-02, 147.514, -2.45757e-02, -1.35164e-02),
]
# The f06's bracket of the mode-1 crossing: (density, velocity, g, frequency in Hz).
NASTRAN_BRACKET = [(0.386688, 148.405, -8.12318e-02, 5.73701), (0.404162, 149.179, 1.03048e-01, 5.89916)]


def _nastran_plate():
    lat = build_lattice([Panel((0.0, 0.0, 0.0), 1.0, (0.0, 10.0, 0.0), 1.0, n_span=20, n_chord=5)])
    b, mach = 0.5, 0.5
    k = np.array([0.0, 0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.14, 0.17, 0.2, 0.23, 0.26, 0.3, 0.4])
    Qjj = pressure_aic(lat, mach, k, b)
    # Rigid plate: z = T3 - x R2 (R2 right-handed about y, nose-up).
    one = np.ones(lat.n)
    shapes = [np.column_stack([one, -p[:, 0]]) for p in (lat.doublet_points, lat.downwash_points)]
    Q = modal_gaf(lat, Qjj, k, b, shapes[0], shapes[1], np.column_stack([0 * one, -one]))
    x = np.array([0.0, 1 / 3, 2 / 3, 1.0])
    m = 280.0 * np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6])
    M = np.array([[m.sum(), -(m * x).sum()], [-(m * x).sum(), (m * x * x).sum()]])
    return M, np.diag([1e5, 1e5]), k, Q, b


def _pk_at(M, K, k, Q, b, rho, V):
    from app.numerics.stability.pk import pk_locus

    q = 0.5 * rho * V * V
    loc = pk_locus(M, np.zeros((2, 2)), K, k, Q, b, (q, q * (1 + 1e-12)), V=V, n_points=3)
    return loc.g[0], loc.freq_hz[0]


def test_two_mode_plate_flutter_matches_nastran():
    from scipy.optimize import brentq

    M, K, k, Q, b = _nastran_plate()
    # The f06 prints the in-vacuo modes as 2.667 and 10.628 Hz.
    f0 = np.sqrt(np.linalg.eigvals(np.linalg.solve(M, K)).real) / (2 * np.pi)
    assert np.allclose(np.sort(f0), [2.667, 10.628], atol=1e-3)
    for rho, V, g1, g2 in NASTRAN_LOW_DENSITY:
        g, _ = _pk_at(M, K, k, Q, b, rho, V)
        assert abs(g[0] - g1) < 1e-4 and abs(g[1] - g2) < 1e-4, (rho, g, g1, g2)
    # The crossing on the density-velocity path, linear between the bracketing points.
    (r0, V0, ga, fa), (r1, V1, gb, fb) = NASTRAN_BRACKET
    t_ref = -ga / (gb - ga)
    V_ref, f_ref = V0 + t_ref * (V1 - V0), fa + t_ref * (fb - fa)  # about 148.75 m/s, 5.81 Hz
    path = lambda t: (r0 + t * (r1 - r0), V0 + t * (V1 - V0))  # noqa: E731
    t_f = brentq(lambda t: _pk_at(M, K, k, Q, b, *path(t))[0][0], 0.0, 1.0, xtol=1e-6)
    rho_f, V_f = path(t_f)
    f_f = _pk_at(M, K, k, Q, b, rho_f, V_f)[1][0]
    assert abs(V_f - V_ref) / V_ref < 0.01
    assert abs(rho_f - (r0 + t_ref * (r1 - r0))) / rho_f < 0.01
    assert abs(f_f - f_ref) / f_ref < 0.01


def test_flap_column_of_the_midspan_section_approaches_theodorsen():
    from app.numerics.theodorsen import typical_section_flap_gaf

    n_chord, half, w0, b, a, c = 8, 33.5, 0.25, 0.5, -0.2, 0.5
    pan = Panel((0.0, 0.0, 0.0), 2 * b, (0.0, half, 0.0), 2 * b,
                span_divisions=_graded_half_span(half, w0, 1.25), n_chord=n_chord)
    n = build_lattice([pan]).n
    # Rear two chordwise boxes over the whole span, hinged at 3/4 chord (c = 0.5 semichords aft of midchord).
    flap = tuple(i for i in range(n) if i % n_chord >= 6)
    lat = build_lattice([pan], [ControlSurface("flap", flap, ((1.5 * b, 0.0, 0.0), (1.5 * b, half, 0.0)))])
    k = np.array([0.05, 0.3, 1.0])
    Qjj = pressure_aic(lat, 0.0, k, b, symmetry="symmetric")
    x_ea = b + a * b
    one, strip = np.ones(n), (np.arange(n) < n_chord).astype(float)
    # Heave (DOWN) and pitch (nose-up) of the whole wing; virtual work on the root strip only.
    z_k = np.column_stack([-strip, -(lat.doublet_points[:, 0] - x_ea) * strip])
    z_j = np.column_stack([-one, -(lat.downwash_points[:, 0] - x_ea)])
    Q = modal_gaf(lat, Qjj, k, b, z_k, z_j, np.column_stack([0 * one, -one])) / w0
    T = typical_section_flap_gaf(k, a, c, b)[:, :2, :]
    err = np.abs(Q - T) / np.abs(T)
    assert Q.shape == (3, 2, 3)
    # Heave and pitch columns as in the strip-limit test; the flap's lift within 8 % with
    # 8 chordwise boxes (its hinge-line pressure singularity converges slowly).
    assert np.all(err[:, 0, :2] < 0.025), err
    assert np.all(err[:, 0, 2] < 0.08), err
    assert np.all(err[:, 1, 2] < 0.2), err
    # Without the control columns the structural block is unchanged.
    assert np.allclose(modal_gaf(lat, Qjj, k, b, z_k, z_j, np.column_stack([0 * one, -one]), controls=False) / w0,
                       Q[:, :, :2])
