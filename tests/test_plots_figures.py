"""Plots checked on the figure objects, pixel-free: axis labels with units, divergence beside flutter,
log scales for log grids, the root-locus mode and frequency window.

Figures are taken with :func:`app.plots.figure.capture` from the same calls
that produce the returned bytes; artists are found by their ids
(``get_gid()``) and compared with the closed-form data they were drawn from.
"""

from __future__ import annotations

import numpy as np
import pytest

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
