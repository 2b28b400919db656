"""Plots checked on the figure objects, pixel-free: axis labels with units, divergence beside flutter,
log scales for log grids, the root-locus mode and frequency window.

Figures are taken with :func:`app.plots.figure.capture` from the same calls
that produce the returned bytes; artists are found by their ids
(``get_gid()``) and compared with the closed-form data they were drawn from.
"""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.text import Text

from app import plots
from app.plots.figure import capture


def _one(call):  # noqa: ANN001, ANN202
    with capture() as figs:
        data = call()
    assert len(figs) == 1 and data
    return figs[0]


def _by_gid(fig, gid: str):  # noqa: ANN001, ANN202
    found = [a for a in fig.findobj() if a.get_gid() == gid]
    assert len(found) == 1, (gid, len(found))
    return found[0]


def _gids(fig, prefix: str) -> list[str]:  # noqa: ANN001
    return sorted({a.get_gid() for a in fig.findobj() if (a.get_gid() or "").startswith(prefix)})


def _legend_texts(fig) -> list[str]:  # noqa: ANN001
    legends = [lg for lg in fig.legends] + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    return [t.get_text() for lg in legends for t in lg.get_texts()]


Q = np.linspace(0.0, 2.0, 33)


def locus(q):  # noqa: ANN001, ANN201
    """Two elastic branches and one far (fictitious-like) branch, linear in q."""
    q = np.asarray(q)[:, None]
    return (np.array([-0.5, -1.0, -3.0]) - np.array([1.0, -0.8, 0.5]) * q
            + 1j * (np.array([20.0, 45.0, 3000.0]) + np.array([3.0, -4.0, 1.0]) * q))


# ---------------------------------------------------------------------------
# divergence beside flutter, with its own legend entry
# ---------------------------------------------------------------------------
def test_root_locus_marks_flutter_and_divergence_with_their_own_legend_entries():
    fig = _one(lambda: plots.root_locus_plot(Q, locus(Q)[:, :2], q_unit="psi", flutter=[(1.25, 43.0, "mode 2")],
                                             divergence=[(1.5, "mode 1")]))
    d = _by_gid(fig, "divergence-1")
    assert (d.get_xdata()[0], d.get_ydata()[0]) == (0.0, 0.0)        # a real root through s = 0
    f = _by_gid(fig, "flutter-1")
    assert (f.get_xdata()[0], f.get_ydata()[0]) == (0.0, 43.0)       # s = i omega_F
    texts = _legend_texts(fig)
    assert "divergence q_D = 1.5 psi (mode 1)" in texts
    assert "flutter q_F = 1.25 psi, 43 rad/s (mode 2)" in texts
    assert d.get_color() != f.get_color() and d.get_marker() != f.get_marker()


def test_vg_marks_divergence_at_zero_frequency_and_flutter_on_the_zero_line():
    x = np.linspace(0.0, 3.0, 31)
    f = np.column_stack([10.0 + x, 30.0 - 2.0 * x])
    g = np.column_stack([0.02 - 0.02 * x, 0.01 + 0.005 * x])
    fig = _one(lambda: plots.vg_plot(x, f, g, xlabel="V, m/s", crossings=[(1.0, 11.0)], divergence=[2.5]))
    ax_g, ax_f = fig.axes
    for gid, ax, xy in (("divergence-1-damping", ax_g, (2.5, 0.0)), ("divergence-1-frequency", ax_f, (2.5, 0.0)),
                        ("crossing-1-damping", ax_g, (1.0, 0.0)), ("crossing-1-frequency", ax_f, (1.0, 11.0))):
        line = _by_gid(fig, gid)
        assert line.axes is ax and (line.get_xdata()[0], line.get_ydata()[0]) == xy, gid
    assert {"flutter", "divergence"} <= set(_legend_texts(fig))
    assert ax_f.get_ylim()[0] <= 0.0           # the zero-frequency divergence point is in view
    assert ax_f.get_xlabel() == "V, m/s"


def test_flutter_boundary_draws_q_D_beside_q_F_and_no_false_no_flutter_marks():
    p = np.linspace(10.0, 100.0, 10)
    qF = np.where(p < 40, 4850.0 + p, np.nan)
    qD = np.where(p > 15, 4040.9, np.nan)
    fig = _one(lambda: plots.flutter_boundary_plot(p, qF, q_D=qD, q_unit="Pa", parameter_name="k_θ, N*m/rad"))
    ax = fig.axes[0]
    np.testing.assert_array_equal(_by_gid(fig, "q_D").get_ydata(), qD)
    np.testing.assert_array_equal(_by_gid(fig, "q_F").get_ydata(), qF)
    assert "divergence q_D, Pa" in _legend_texts(fig) and "flutter q_F, Pa" in _legend_texts(fig)
    assert ax.get_ylabel() == "dynamic pressure q_F, q_D, Pa"
    # Only points with neither flutter nor divergence are marked "none in range": here none.
    assert not _gids(fig, "no-flutter")
    only = _one(lambda: plots.flutter_boundary_plot(p, qF, q_D=np.full(10, np.nan), parameter_name="k"))
    np.testing.assert_array_equal(_by_gid(only, "no-flutter").get_xdata(), p[p >= 40])
    assert "no flutter or divergence in range" in _legend_texts(only)


def test_sweep_2d_hatches_cells_where_divergence_comes_first():
    a, b = np.linspace(1.0, 2.0, 4), np.linspace(0.0, 1.0, 3)
    Z = 10.0 + a[:, None] + b[None, :]
    Z[0, 0] = np.nan
    D = np.full_like(Z, np.nan)
    D[0, 0] = 5.0           # divergence without flutter
    D[1, :] = 1.0           # below q_F
    D[2, :] = 99.0          # above q_F: flutter comes first
    fig = _one(lambda: plots.sweep_2d_plot(a, b, Z, names=("a", "b"), zlabel="q_F, Pa", divergence=D))
    cells = _by_gid(fig, "divergence-cells")
    assert len(cells.get_paths()) == 1 + 3
    assert "divergence first (q_D below q_F)" in _legend_texts(fig)


# ---------------------------------------------------------------------------
# capture
# ---------------------------------------------------------------------------
def test_capture_keeps_only_this_threads_figures_in_order():
    from concurrent.futures import ThreadPoolExecutor

    w = np.logspace(-1, 2, 31)
    with capture() as outer:
        with ThreadPoolExecutor(1) as pool:
            pool.submit(lambda: plots.bode_plot(w, 1 / (1 + 1j * w))).result()
        with capture() as inner:
            plots.bode_plot(w, 1 / (1 + 1j * w), title="inner")
        plots.bode_plot(w, 1 / (1 + 1j * w), title="outer")
    assert [f._suptitle.get_text() for f in outer] == ["inner", "outer"]
    assert [f._suptitle.get_text() for f in inner] == ["inner"]


# ---------------------------------------------------------------------------
# root locus: window, rays, title, units, labels apart
# ---------------------------------------------------------------------------
def test_root_locus_window_rays_title_and_units():
    z = locus(Q)
    fig = _one(lambda: plots.root_locus_plot(Q, z, q_unit="Pa", symbol_every=0.5, omega_max=100.0))
    ax = fig.axes[0]
    # The far branch (3000 rad/s) does not set the view: the window ends at omega_max.
    lo, hi = ax.get_ylim()
    assert 45.0 < hi <= 100.0 and lo < 20.0       # both elastic branches (20 ... 45 rad/s) in view
    x_lo, x_hi = ax.get_xlim()
    assert x_lo > -3.0 - 0.5 * 2.0            # the far branch's Re does not set the view either
    assert x_lo < 0.0 < x_hi
    assert fig._suptitle.get_text() == "Root locus, q = 0 … 2 Pa"
    assert "q = 0.5 Pa" in _legend_texts(fig) and "q = 2 Pa" in _legend_texts(fig)
    assert ax.get_xlabel() == "Re(s), rad/s" and ax.get_ylabel() == "Im(s), rad/s"
    # Constant-zeta rays through the origin: s = r(-zeta + i sqrt(1 - zeta^2)).
    assert _gids(fig, "zeta-0") == ["zeta-0.05", "zeta-0.1", "zeta-0.2", "zeta-0.3"]
    for zeta in (0.05, 0.3):
        (x0, x1), (y0, y1) = (_by_gid(fig, f"zeta-{zeta:g}").get_xdata(), _by_gid(fig, f"zeta-{zeta:g}").get_ydata())
        assert (x0, y0) == (0.0, 0.0)
        assert -x1 / np.hypot(x1, y1) == pytest.approx(zeta, rel=1e-12)
    # The far branch's label is not written into the window.
    assert _gids(fig, "label-") == ["label-1", "label-2"]


def test_root_locus_view_follows_the_oscillatory_roots_not_a_divergence_running_far_right():
    """A pair that splits on the real axis and whose upper root runs to Re s = +240 (as a divergence
    does past q_D) beside two oscillatory branches within Re -2 ... +1.2: the view's real extent is
    that of the oscillatory roots (with the imaginary axis and its 6 % strip), the real root runs off
    it and a note says so.  With real roots only, they set the view and there is no note."""
    q = np.linspace(0.0, 2.0, 41)
    t = q[:, None]
    osc = (np.array([-0.5, -2.0]) + np.array([0.85, 0.3]) * t) + 1j * (np.array([20.0, 45.0]) - 2.0 * t)
    real = np.where(q < 1.0, -0.2 + 1j * 6.0 * np.sqrt(np.clip(1.0 - q, 0.0, None)), -0.2 + 240.0 * (q - 1.0))
    z = np.column_stack([osc, real])
    fig = _one(lambda: plots.root_locus_plot(q, z, divergence=[1.0 + 0.2 / 240.0]))
    x_lo, x_hi = fig.axes[0].get_xlim()
    assert -2.3 < x_lo < -2.0 and 1.2 < x_hi < 1.6
    assert "beyond the view" in _by_gid(fig, "view-clipped").get_text()
    only_real = np.column_stack([-1.0 - q, -3.0 + 240.0 * q]).astype(complex)
    fig = _one(lambda: plots.root_locus_plot(q, only_real))
    x_lo, x_hi = fig.axes[0].get_xlim()
    assert x_lo < -3.0 and x_hi > 477.0
    assert not _gids(fig, "view-clipped")


def test_root_locus_labels_near_the_origin_do_not_overlap():
    q = np.linspace(0.0, 1.0, 11)[:, None]
    # Four branches starting within 1 rad/s of each other near the origin, one far.
    z = (np.array([-0.1, -0.12, -0.15, -0.11, -2.0]) - 0.5 * q
         + 1j * (np.array([0.5, 0.9, 1.2, 1.5, 60.0]) + np.array([1, 2, 3, 4, 5]) * q))
    fig = _one(lambda: plots.root_locus_plot(q[:, 0], z))
    fig.draw_without_rendering()
    r = fig.canvas.get_renderer()
    # The text of each label (an annotation's own extent also covers its leader line).
    boxes = [Text.get_window_extent(_by_gid(fig, f"label-{j}"), r) for j in range(1, 6)]
    for a in range(5):
        for b in range(a + 1, 5):
            assert not boxes[a].overlaps(boxes[b]), (a + 1, b + 1)
    # A moved label keeps a leader line to its branch's first point.
    moved = [_by_gid(fig, f"label-{j}") for j in range(2, 5)]
    assert any(t.arrow_patch is not None for t in moved)
    assert _by_gid(fig, "label-1").xy == (z[0, 0].real, z[0, 0].imag)


# ---------------------------------------------------------------------------
# V-g: unstable side, NASTRAN g
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("side", ["below", "above"])
def test_vg_shades_the_unstable_side_of_the_damping_convention(side):
    x = np.linspace(0.0, 3.0, 31)
    g = np.column_stack([0.02 - 0.02 * x])
    fig = _one(lambda: plots.vg_plot(x, 10.0 + x, g if side == "below" else -2.0 * g, unstable=side,
                                     damping_label="g"))
    ax_g = fig.axes[0]
    fig.draw_without_rendering()
    box = _by_gid(fig, "unstable-damping").get_window_extent()
    y0, y1 = ax_g.transData.inverted().transform(box.get_points())[:, 1]
    lo, hi = ax_g.get_ylim()
    np.testing.assert_allclose((y0, y1), (lo, 0.0) if side == "below" else (0.0, hi), atol=1e-9 * (hi - lo))


# ---------------------------------------------------------------------------
# flutter boundary: units, a break at a change of mode, natural frequencies too
# ---------------------------------------------------------------------------
def test_flutter_boundary_breaks_the_frequency_line_at_a_change_of_mode():
    p = np.linspace(1.0, 8.0, 8)
    wF = np.array([5.0, 5.2, 5.4, 9.0, 9.1, 9.2, 9.3, np.nan])
    mode = [1, 1, 1, 2, 2, 2, 2, None]
    fig = _one(lambda: plots.flutter_boundary_plot(p, 100.0 + p, omega_F_hz=wF, flutter_mode=mode, q_unit="psi",
                                                   parameter_name="k, lb-in/rad"))
    line = _by_gid(fig, "omega_F")
    y = line.get_ydata()
    # A gap between p = 3 (mode 1) and p = 4 (mode 2): no segment joins 5.4 Hz to 9.0 Hz.
    i = int(np.flatnonzero(np.isnan(y))[0])
    assert list(y[:i]) == [5.0, 5.2, 5.4] and y[i + 1] == 9.0
    assert fig.axes[0].get_ylabel() == "dynamic pressure q_F, psi"
    assert fig.axes[1].get_ylabel() == "flutter frequency ω_F/2π, Hz"


def test_flutter_boundary_with_natural_frequencies_draws_both_panels():
    p = np.linspace(1.0, 8.0, 8)
    nat = np.column_stack([np.full(8, 3.0), 4.0 + p])
    fig = _one(lambda: plots.flutter_boundary_plot(p, 100.0 + p, omega_F_hz=4.5 + p, natural_hz=nat,
                                                   parameter_name="k"))
    ax_q, ax_f = fig.axes
    assert _by_gid(fig, "q_F").axes is ax_q and _by_gid(fig, "omega_F").axes is ax_f
    np.testing.assert_array_equal(_by_gid(fig, "natural-2").get_ydata(), nat[:, 1])
    assert ax_f.get_ylabel() == "frequency, Hz" and ax_f.get_xlabel() == "k"


# ---------------------------------------------------------------------------
# 2-D sweep: log axis for log-spaced values, contour labels spread over the plot
# ---------------------------------------------------------------------------
def test_sweep_2d_log_axis_and_contour_labels_near_the_middle():
    a, b = np.logspace(1, 4, 13), np.linspace(0.0, 1.0, 6)
    Z = np.log10(a)[:, None] + 2.0 * b[None, :]
    fig = _one(lambda: plots.sweep_2d_plot(a, b, Z, names=("k_1, N/m", "m"), zlabel="q_F, Pa", log_x=True))
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "linear"
    labels = [t for t in ax.texts]
    assert len(labels) >= 4
    # Each label sits on its level's contour (Z = level) and, in log10 x, in the middle half of the plot.
    for t in labels:
        x, y = t.get_position()
        assert np.log10(x) + 2.0 * y == pytest.approx(float(t.get_text()), abs=0.02)
    xs = np.log10([t.get_position()[0] for t in labels])
    # Not piled up at the left edge: spread over the decades, at most the one level that only
    # touches the corner labelled there.
    assert np.ptp(xs) > 1.5 and np.sum(xs < 1.0 + 0.1) <= 1 and len(set(np.round(xs, 6))) == len(xs)


# ---------------------------------------------------------------------------
# RFA terms: 0-based as requested
# ---------------------------------------------------------------------------
def test_rfa_term_titles_use_the_requested_0_based_indices():
    k = np.linspace(0.0, 1.5, 8)
    Q = (1.0 + 1j * k)[:, None, None] * np.ones((1, 2, 3))
    fig = _one(lambda: plots.rfa_fit_plot(k, Q, Q, [(0, 0), (1, 2)]))
    assert [ax.get_title() for ax in fig.axes if ax.get_visible()] == ["Q[0,0]", "Q[1,2]"]
    assert _gids(fig, "fit-") == ["fit-0-0", "fit-1-2"]


# ---------------------------------------------------------------------------
# Bode: computed margins drawn; time response: units on the axes
# ---------------------------------------------------------------------------
def test_bode_draws_gain_and_phase_margins_of_the_loop():
    from app.numerics.control import loop_margins

    w = np.logspace(-1, 2, 400)
    L = 4.0 / (1.0 + 1j * w) ** 3     # closed form: phase crossover sqrt(3) rad/s, |L| = 1/2 there
    m = loop_margins(w, L)
    margins = {"gain_margin_db": m.gain_margin_db, "phase_margin_deg": m.phase_margin_deg,
               "phase_crossover_rad_s": m.phase_crossover, "gain_crossover_rad_s": m.gain_crossover}
    fig = _one(lambda: plots.bode_plot(w, 1.0 / (1.0 + 1j * w), loop=L, margins=margins))
    gm = _by_gid(fig, "gain-margin").get_xydata()
    np.testing.assert_allclose(gm, [[np.sqrt(3.0), 0.0], [np.sqrt(3.0), -20 * np.log10(2.0)]], rtol=1e-3, atol=1e-3)
    w_gc = np.sqrt(4.0 ** (2 / 3) - 1.0)                       # |L| = 1
    pm_closed = 180.0 - 3.0 * np.degrees(np.arctan(w_gc))
    pm = _by_gid(fig, "phase-margin").get_xydata()
    assert pm[0, 0] == pytest.approx(w_gc, rel=1e-3) and pm[0, 1] == pytest.approx(-180.0, abs=1e-6)
    assert pm[1, 1] - pm[0, 1] == pytest.approx(pm_closed, abs=0.05)
    texts = _legend_texts(fig)
    assert any(t.startswith("gain margin 6.02") for t in texts) and any(t.startswith("phase margin") for t in texts)
    with pytest.raises(ValueError, match="^margins:"):
        plots.bode_plot(w, L, margins=margins)


def test_time_history_axes_carry_units():
    t = np.linspace(0.0, 2.0, 41)
    fig = _one(lambda: plots.time_history_plot(t, [np.sin(t), np.cos(t)], labels=[["y"], ["δ1"]],
                                               ylabels=["sensors (displacement), m", "deflections δ, rad"]))
    assert [ax.get_ylabel() for ax in fig.axes] == ["sensors (displacement), m", "deflections δ, rad"]
    assert fig.axes[-1].get_xlabel() == "time t, s"


# ---------------------------------------------------------------------------
# the new arguments are checked like the others
# ---------------------------------------------------------------------------
_X = np.linspace(0.0, 1.0, 5)
BAD = [
    ("omega_max", lambda: plots.root_locus_plot(Q, locus(Q), omega_max=-1.0)),
    ("zeta_rays", lambda: plots.root_locus_plot(Q, locus(Q), zeta_rays=(0.1, 1.5))),
    (r"divergence\[0\]", lambda: plots.root_locus_plot(Q, locus(Q), divergence=[(1.0, 2.0, "x")])),
    (r"flutter\[0\]", lambda: plots.root_locus_plot(Q, locus(Q), flutter=[1.0])),
    (r"divergence\[0\]", lambda: plots.vg_plot(_X, _X, _X, divergence=[np.inf])),
    ("unstable", lambda: plots.vg_plot(_X, _X, _X, unstable="left")),
    ("q_D", lambda: plots.flutter_boundary_plot(_X, _X, q_D=_X[:3], parameter_name="p")),
    ("flutter_mode", lambda: plots.flutter_boundary_plot(_X, _X, flutter_mode=[1, 2], parameter_name="p")),
    ("flutter_mode", lambda: plots.flutter_boundary_plot(_X, _X, flutter_mode=[1.5] * 5, parameter_name="p")),
    ("natural_hz", lambda: plots.flutter_boundary_plot(_X, _X, natural_hz=np.ones((4, 2)), parameter_name="p")),
    ("divergence", lambda: plots.sweep_2d_plot(_X, _X[:3], np.ones((5, 3)), names=("a", "b"), zlabel="z",
                                               divergence=np.ones((3, 5)))),
    ("margins", lambda: plots.bode_plot(_X + 1.0, np.ones(5), loop=np.ones(5), margins={"gm": 1.0})),
    ("loop", lambda: plots.bode_plot(_X + 1.0, np.ones(5), loop=np.ones(4))),
]


@pytest.mark.parametrize("name, call", BAD, ids=[f"{i}-{n}" for i, (n, _) in enumerate(BAD)])
def test_new_arguments_raise_value_error_naming_the_argument(name, call):  # noqa: ANN001
    with pytest.raises(ValueError, match=rf"^{name}:"):
        call()


def test_vg_labels_of_neighbouring_crossings_stay_apart_and_inside_the_axes():
    # Three flutter crossings within a tenth of the abscissa of each other, two in its last sixth, and
    # a long title: the crossing labels must not overlap, must stay inside the damping axes, and the
    # title must stay inside the figure (wrapped).
    x = np.linspace(0.0, 100.0, 51)
    f = np.stack([10 + 0 * x, 12 + 0 * x, 30 - 0.1 * x], axis=1)
    g = np.stack([0.02 - 0.0004 * x, 0.01 - 0.0001 * x, 0.05 + 0 * x], axis=1)
    cross = [(88.0, 10.0, "flutter 88.00"), (93.0, 12.0, "flutter 93.00"), (97.0, 11.0, "flutter 97.00")]
    title = "V-g and V-f, matched, ρ = 1.147e-07 lbf*s^2/in⁴, V = 100 … 30000 in/s, a long flight title"
    fig = _one(lambda: plots.vg_plot(x, f, g, xlabel="V, m/s", crossings=cross, title=title, fmt="png"))
    r = fig.canvas.get_renderer()
    boxes = [_by_gid(fig, f"crossing-{n}-label").get_window_extent(r) for n in (1, 2, 3)]
    for i in range(3):
        for j in range(i + 1, 3):
            assert not boxes[i].overlaps(boxes[j]), (i, j)
    ax_box = fig.axes[0].get_window_extent(r)
    assert all(b.x1 <= ax_box.x1 + 1 and b.x0 >= ax_box.x0 - 1 for b in boxes)
    sup = fig._suptitle
    assert "\n" in sup.get_text() and sup.get_text().replace("\n", " ") == title
    tb, fb = sup.get_window_extent(r), fig.bbox
    assert tb.x0 >= fb.x0 and tb.x1 <= fb.x1


def test_vg_damping_axis_follows_the_oscillatory_roots_not_the_real_ones():
    # A flutter mode within ±3 % damping and a real root at ζ = +1 turning to -1: drawn to scale the
    # real root would leave the flutter mode a band 3 % of the axis high.  The axis spans the
    # oscillatory damping and zero (with an 8 % margin), and a note says real roots run off it.
    x = np.linspace(0.0, 10.0, 41)
    f = np.stack([5.0 + 0 * x, 0 * x], axis=1)
    g = np.stack([0.03 - 0.006 * x, np.where(x < 7.0, 1.0, -1.0)], axis=1)
    fig = _one(lambda: plots.vg_plot(x, f, g, xlabel="V, m/s", crossings=[(5.0, 5.0)], divergence=[7.0], fmt="svg"))
    lo, hi = fig.axes[0].get_ylim()
    span = 0.03 - (-0.03)
    assert lo == pytest.approx(-0.03 - 0.08 * span, rel=1e-9) and hi == pytest.approx(0.03 + 0.08 * span, rel=1e-9)
    assert "beyond the axis" in _by_gid(fig, "damping-clipped").get_text()
    # Without real roots the axis is matplotlib's own and no note is drawn.
    fig = _one(lambda: plots.vg_plot(x, f[:, :1], g[:, :1], fmt="svg"))
    assert not _gids(fig, "damping-clipped")
    assert fig.axes[0].get_ylim()[1] < 0.05
    # An oscillatory pair about to split reaches ζ near 1 on its own: the window caps the axis.
    heavy = np.stack([g[:, 0], np.linspace(0.0, 0.99, x.size)], axis=1)
    fig = _one(lambda: plots.vg_plot(x, f + 1.0, heavy, damping_window=0.3, fmt="svg"))
    assert fig.axes[0].get_ylim()[1] == pytest.approx(0.3) and _gids(fig, "damping-clipped")
    with pytest.raises(ValueError, match="damping_window"):
        plots.vg_plot(x, f, g, damping_window=0.0)


def test_annotation_numbers_are_written_out_between_one_thousand_and_a_million():
    # V-g labels and titles read "flutter 12702" (in/s), not "1.27e+04", which drops a digit.
    from app.plots.figure import amount, number

    assert [number(v) for v in (12702.4, 999.94, 3.0871, 250.0, -45210.0, 0.0)] == \
        ["12702", "999.9", "3.087", "250", "-45210", "0"]
    assert [number(v) for v in (1.1468e-7, 2.5e7, float("nan"))] == ["1.147e-07", "2.5e+07", "nan"]
    assert amount(19767.2, "in/s") == "19767 in/s"


def test_titles_wrap_between_words_but_never_inside_a_quantity():
    from app.plots.figure import _wrap

    title = "Root locus (Eq. 14), V = 31.1 m/s, q = 0 … 15700 Pa"
    for width in range(20, len(title) + 1):
        lines = _wrap(title, width).split("\n")
        assert " ".join(lines) == title
        assert not any(ln.split(" ")[0] in ("Pa", "m/s", "=", "…") for ln in lines[1:]), (width, lines)
        assert not any(ln.endswith(("=", "…")) for ln in lines), (width, lines)


def test_every_plot_function_documents_its_output_options():
    # The {output} field of each plot function's docstring is filled by @output_doc; one left
    # undecorated would show the placeholder in the API reference.
    names = [n for n in plots.__all__ if n.endswith("_plot")]
    assert "vg_plot" in names and len(names) >= 8
    for n in names:
        doc = getattr(plots, n).__doc__ or ""
        assert "{output}" not in doc and "fmt :" in doc, n
