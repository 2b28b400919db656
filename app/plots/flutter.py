"""Flutter boundaries over structural variations: ``q_F`` and ``omega_F`` (Eq. 14 crossings)
against one parameter, and a result (e.g. ``q_F``) as a heat map over a two-parameter sweep.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib as mpl
import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from app.plots import checks
from app.plots.figure import (COLORS, DIVERGENCE, DPI, grid, legend, linestyle, output, output_doc, quantity,
                              scales)

#: Grey of sweep cells without a value.
NO_VALUE = "0.85"


def _per_point(v, name: str, n: int, per: str) -> np.ndarray:
    v = checks.vector(v, name, allow_nan=True)
    if v.size != n:
        raise ValueError(f"{name}: needs {n} values (one per {per}), got {v.size}")
    return v


def _break_at_mode_changes(p: np.ndarray, y: np.ndarray, mode: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """``(p, y)`` with a NaN inserted between neighbours of different mode, so the line is not drawn across."""
    if mode is None or p.size < 2:
        return p, y
    cut = np.flatnonzero(mode[1:] != mode[:-1]) + 1
    return np.insert(p, cut, np.nan), np.insert(y, cut, np.nan)


def _modes(flutter_mode, n: int) -> np.ndarray | None:
    if flutter_mode is None:
        return None
    m = np.array([-1 if v is None else v for v in flutter_mode], dtype=object)
    try:
        m = m.astype(float)
    except (TypeError, ValueError):
        raise ValueError("flutter_mode: must be integers (None or -1 for no flutter)") from None
    if m.ndim != 1 or m.size != n:
        raise ValueError(f"flutter_mode: needs {n} values (one per p), got {m.size}")
    if not np.all(np.isfinite(m)) or np.any(m != np.round(m)):
        raise ValueError("flutter_mode: must be integers (None or -1 for no flutter)")
    return m.astype(int)


@output_doc("(7.0, 4.8), or (7.0, 7.4) with natural_hz")
def flutter_boundary_plot(p, q_F, *, parameter_name: str, omega_F_hz=None, q_D=None, flutter_mode=None,
                          natural_hz=None, reference=None, unstable_at_start=None, log_x: bool = False, q_unit: str = "",
                          q_label: str | None = None, title: str | None = None, fmt: str = "svg",
                          figsize=None, dpi: int = DPI) -> bytes:
    """Flutter (and divergence) dynamic pressure and the flutter frequency against a variation parameter.

    ``q_F`` on the left axis with the divergence dynamic pressure ``q_D``
    beside it (its own line and legend entry: the stability boundary is
    the lower of the two); ``omega_F / 2 pi`` dashed on a twin right axis,
    or -- with ``natural_hz`` -- in a second panel over the natural
    frequencies.  The flutter-frequency line is broken where the flutter
    mode changes.  Parameter values without flutter or divergence in the
    searched range are marked with ``x`` along the bottom of the plot.

    Parameters
    ----------
    p : array_like, shape (n_p,)
        Parameter values, finite, strictly increasing (positive with
        ``log_x``).
    q_F : array_like, shape (n_p,)
        Flutter dynamic pressures; NaN where no flutter was found.
    parameter_name : str
        Abscissa label (with its unit).
    omega_F_hz : array_like, shape (n_p,), optional
        Flutter frequencies in Hz (despite the name of the quantity,
        ``omega_F / 2 pi``); NaN allowed.
    q_D : array_like, shape (n_p,), optional
        Divergence dynamic pressures; NaN where none was found.
    flutter_mode : sequence of int, shape (n_p,), optional
        Structural mode of the flutter branch per point (None or -1 for
        none); the frequency line is not drawn across a change of mode.
    natural_hz : array_like, shape (n_p, m), optional
        Natural frequencies per point (Eq. 23), drawn in a lower panel
        together with the flutter frequency.
    reference : tuple, optional
        ``(p_ref, q_F_ref)`` or ``(p_ref, q_F_ref, omega_F_ref_hz)``, e.g.
        direct (full-order) results, drawn as open black markers.
    unstable_at_start : array_like of bool, shape (n_p,), optional
        Points already unstable at the searched range's low end: their
        crossings in the range are not the boundary, so they are left out of
        the ``q_F``/``q_D`` lines and marked with a red triangle along the
        bottom instead.
    log_x : bool, optional
        Logarithmic abscissa.
    q_unit : str, optional
        Unit of ``q_F`` and ``q_D`` (e.g. ``"Pa"``), written on the axis.
    q_label : str, optional
        Left ordinate label; default ``"dynamic pressure q_F, q_D, <q_unit>"``.
    {output}

    Returns
    -------
    bytes
        The encoded image.  SVG ids: ``q_F``, ``q_D``, ``omega_F``,
        ``no-flutter``, ``unstable-at-start``, ``natural-<j>``, ``reference-q_F``,
        ``reference-omega_F``.

    Examples
    --------
    >>> import numpy as np
    >>> k = np.linspace(0.1, 1.0, 10)
    >>> qF = np.where(k > 0.2, 1.5 + k, np.nan)
    >>> flutter_boundary_plot(k, qF, omega_F_hz=10 + 20 * k, q_D=np.full(10, 2.2), q_unit="psi",
    ...                       parameter_name="k_θ / k_θ0")[:5]
    b'<?xml'
    """
    p = checks.vector(p, "p", increasing=True, positive=log_x)
    qf = _per_point(q_F, "q_F", p.size, "p")
    wf = None if omega_F_hz is None else _per_point(omega_F_hz, "omega_F_hz", p.size, "p")
    qd = None if q_D is None else _per_point(q_D, "q_D", p.size, "p")
    mode = _modes(flutter_mode, p.size)
    nat = None if natural_hz is None else checks.columns(natural_hz, "natural_hz", p.size)
    start = np.zeros(p.size, bool)
    if unstable_at_start is not None:
        start = np.asarray(unstable_at_start, dtype=bool).reshape(-1)
        if start.size != p.size:
            raise ValueError(f"unstable_at_start: expected {p.size} values (one per point of p), got {start.size}")
        qf = np.where(start, np.nan, qf)
        qd = None if qd is None else np.where(start, np.nan, qd)
        wf = None if wf is None else np.where(start, np.nan, wf)
    ref = None
    if reference is not None:
        parts = checks.parts(reference, "reference", (2, 3))
        p_ref = checks.vector(parts[0], "reference[0]", increasing=True, positive=log_x)
        ref = [p_ref] + [_per_point(part, f"reference[{n}]", p_ref.size, "reference[0]")
                         for n, part in enumerate(parts[1:], start=1)]
    parameter_name = checks.text(parameter_name, "parameter_name")
    q_unit = checks.text(q_unit, "q_unit")
    if q_label is None:
        q_label = quantity("dynamic pressure q_F" + (", q_D" if qd is not None else ""), q_unit)
    q_label = checks.text(q_label, "q_label")
    out = output(fmt, title, figsize, dpi, (7.0, 7.4) if nat is not None else (7.0, 4.8))

    fig = out.figure()
    if nat is not None:
        ax, ax_n = fig.subplots(2, 1, sharex=True, height_ratios=(1.0, 1.0))
    else:
        ax, ax_n = fig.add_subplot(), None
    scales(ax, log_x=log_x)
    handles = []
    (h,) = ax.plot(p, qf, color=COLORS[0], lw=1.6, marker="o", ms=4, label=quantity("flutter q_F", q_unit),
                   gid="q_F", zorder=3)
    handles.append(h)
    if qd is not None:
        (h,) = ax.plot(p, qd, color=DIVERGENCE, lw=1.6, ls="-.", marker="D", ms=4,
                       label=quantity("divergence q_D", q_unit), gid="q_D", zorder=3)
        handles.append(h)
    none = np.isnan(qf) & (np.isnan(qd) if qd is not None else True) & ~start
    if np.any(start):
        (h,) = ax.plot(p[start], np.full(int(start.sum()), 0.03), ls="none", marker="^", ms=7, color=DIVERGENCE,
                       transform=ax.get_xaxis_transform(), clip_on=False, label="unstable at the range's start",
                       gid="unstable-at-start", zorder=4)
        handles.append(h)
    if np.any(none):
        what = "no flutter or divergence in range" if qd is not None else "no flutter in range"
        (h,) = ax.plot(p[none], np.full(int(none.sum()), 0.03), ls="none", marker="x", ms=7, mew=1.4,
                       color="0.35", transform=ax.get_xaxis_transform(), clip_on=False,
                       label=what, gid="no-flutter", zorder=4)
        handles.append(h)
    if ref is not None:
        (h,) = ax.plot(ref[0], ref[1], ls="none", marker="s", ms=6, mfc="none", mec="black", mew=1.1,
                       label="q_F reference", gid="reference-q_F", zorder=4)
        handles.append(h)
    ax.set_ylabel(q_label, color=COLORS[0])
    grid(ax, which="both")
    f_label = quantity("flutter frequency ω_F/2π", "Hz")
    if nat is not None:
        for j in range(nat.shape[1]):
            ax_n.plot(p, nat[:, j], lw=1.0, color="0.55", ls=linestyle(j), zorder=2, gid=f"natural-{j + 1}")
        handles.append(Line2D([], [], lw=1.0, color="0.55", label="natural frequencies (Eq. 23)"))
        ax_n.set_ylabel(quantity("frequency", "Hz"))
        ax_n.set_xlabel(parameter_name)
        grid(ax_n, which="both")
        ax_w = ax_n
    else:
        ax.set_xlabel(parameter_name)
        ax_w = ax.twinx() if wf is not None or (ref is not None and len(ref) == 3) else None
        if ax_w is not None:
            ax_w.set_ylabel(f_label, color=COLORS[1])
    if ax_w is not None:
        if wf is not None:
            pw, yw = _break_at_mode_changes(p, wf, mode)
            (h,) = ax_w.plot(pw, yw, color=COLORS[1], lw=1.3, ls="--", marker="^", ms=4,
                             label="ω_F/2π", gid="omega_F", zorder=3)
            handles.append(h)
        if ref is not None and len(ref) == 3:
            (h,) = ax_w.plot(ref[0], ref[2], ls="none", marker="D", ms=5, mfc="none", mec="0.25", mew=1.1,
                             label="ω_F/2π reference", gid="reference-omega_F", zorder=4)
            handles.append(h)
    legend(ax, handles)
    return out.encode(fig)


def _edges(v: np.ndarray, log: bool) -> np.ndarray:
    """Cell edges around strictly increasing centres (geometric midpoints on a log axis)."""
    u = np.log(v) if log else v
    mid = 0.5 * (u[1:] + u[:-1])
    e = np.concatenate([[u[0] - (mid[0] - u[0])], mid, [u[-1] + (u[-1] - mid[-1])]])
    return np.exp(e) if log else e


def _levels(levels) -> int | np.ndarray:
    if levels is None:
        return 8
    if isinstance(levels, (int, np.integer)) and not isinstance(levels, bool):
        if not 1 <= levels <= 100:
            raise ValueError(f"levels: count must lie in [1, 100], got {levels}")
        return int(levels)
    return checks.vector(levels, "levels", increasing=True)


def _label_positions(cs, x: np.ndarray, y: np.ndarray, log_x: bool, log_y: bool) -> list[tuple[float, float]]:
    """One label position per contour level: the vertex nearest the middle of the plot (in axis scale)."""
    fx = np.log10 if log_x else (lambda v: v)
    fy = np.log10 if log_y else (lambda v: v)
    cx, cy = 0.5 * (fx(x[0]) + fx(x[-1])), 0.5 * (fy(y[0]) + fy(y[-1]))
    wx, wy = max(fx(x[-1]) - fx(x[0]), 1e-300), max(fy(y[-1]) - fy(y[0]), 1e-300)
    out = []
    for segs in cs.allsegs:
        pts = [sg for sg in segs if len(sg)]
        if not pts:
            continue
        v = np.vstack(pts)
        d = ((fx(v[:, 0]) - cx) / wx) ** 2 + ((fy(v[:, 1]) - cy) / wy) ** 2
        i = int(np.argmin(d))
        out.append((float(v[i, 0]), float(v[i, 1])))
    return out


@output_doc("(7.0, 5.2)")
def sweep_2d_plot(p1, p2, Z, *, names, zlabel: str, log_x: bool = False, log_y: bool = False,
                  levels=None, divergence=None, title: str | None = None, fmt: str = "svg", figsize=None,
                  dpi: int = DPI) -> bytes:
    """Heat map with labelled contours of a result over a two-parameter sweep.

    E.g. ``q_F`` over two stiffnesses.  Cells without a value (NaN, e.g.
    no flutter in range) are drawn light grey and listed in the legend;
    with ``divergence``, cells whose divergence dynamic pressure lies below
    ``Z`` (or that diverge without flutter) are hatched, with their own
    legend entry.  Each contour level is labelled once, at its point
    nearest the middle of the plot.

    Parameters
    ----------
    p1 : array_like, shape (n1,)
        First parameter (abscissa), finite, strictly increasing, at least
        two values (positive with ``log_x``).
    p2 : array_like, shape (n2,)
        Second parameter (ordinate), same rules (``log_y``).
    Z : array_like, shape (n1, n2)
        ``Z[i, j]`` is the result at ``(p1[i], p2[j])``; NaN allowed, at
        least one finite value.
    names : (str, str)
        Axis labels of ``p1`` and ``p2``.
    zlabel : str
        Colour-bar label (with its unit).
    log_x, log_y : bool, optional
        Logarithmic axes (for log-spaced values).
    levels : int or array_like, optional
        Contour levels (count or increasing values); default 8 automatic.
    divergence : array_like, shape (n1, n2), optional
        Divergence dynamic pressure ``q_D`` per cell, NaN where none.
    {output}

    Returns
    -------
    bytes
        The encoded image.  SVG ids: ``heatmap``, ``contours``,
        ``divergence-cells``.

    Examples
    --------
    >>> import numpy as np
    >>> a, b = np.linspace(1, 2, 5), np.linspace(0, 1, 4)
    >>> Z = a[:, None] + b[None, :] ** 2
    >>> sweep_2d_plot(a, b, Z, names=("k_1", "k_2"), zlabel="q_F")[:5]
    b'<?xml'
    """
    out = output(fmt, title, figsize, dpi, (7.0, 5.2))
    x = checks.vector(p1, "p1", increasing=True, positive=log_x, min_len=2)
    y = checks.vector(p2, "p2", increasing=True, positive=log_y, min_len=2)
    Zv = checks.numeric(Z, "Z")
    if Zv.shape != (x.size, y.size):
        raise ValueError(f"Z: must have shape (len(p1), len(p2)) = ({x.size}, {y.size}), got {Zv.shape}")
    checks.finite(Zv, "Z", allow_nan=True)
    has_value = np.isfinite(Zv)
    div = None
    if divergence is not None:
        div = checks.numeric(divergence, "divergence")
        if div.shape != Zv.shape:
            raise ValueError(f"divergence: must have the shape of Z {Zv.shape}, got {div.shape}")
        checks.finite(div, "divergence", allow_nan=True)
    first = np.isfinite(div) & (~has_value | (div < np.where(has_value, Zv, np.inf))) if div is not None else None
    if not np.any(has_value) and (first is None or not np.any(first)):
        raise ValueError("Z: no finite value to plot")
    if isinstance(names, str) or not isinstance(names, Sequence) or len(names) != 2 or not all(
            isinstance(s, str) for s in names):
        raise ValueError("names: must be two strings (labels of p1 and p2)")
    zlabel = checks.text(zlabel, "zlabel")
    lev = _levels(levels)

    fig, ax = out.axes(log_x=log_x, log_y=log_y)
    cmap = mpl.colormaps["viridis"].with_extremes(bad=NO_VALUE)
    data = np.ma.masked_invalid(Zv.T)
    ex, ey = _edges(x, log_x), _edges(y, log_y)
    mesh = ax.pcolormesh(ex, ey, data, cmap=cmap, shading="flat", gid="heatmap")
    if not np.any(has_value):
        mesh.set_clim(0.0, 1.0)
    cbar = fig.colorbar(mesh, ax=ax)
    cbar.set_label(zlabel)
    handles = []
    if int(has_value.sum()) >= 4 and float(np.nanmax(Zv)) > float(np.nanmin(Zv)):
        cs = ax.contour(x, y, data, levels=lev, colors="black", linewidths=0.7)
        cs.set_gid("contours")
        spots = _label_positions(cs, x, y, log_x, log_y)
        if spots:
            ax.clabel(cs, fmt=lambda v: f"{v:.3g}", fontsize=7, manual=spots)
    if not np.all(has_value):
        handles.append(Patch(facecolor=NO_VALUE, edgecolor="0.5", label="no value"))
    if first is not None and np.any(first):
        cells = [[(ex[i], ey[j]), (ex[i + 1], ey[j]), (ex[i + 1], ey[j + 1]), (ex[i], ey[j + 1])]
                 for i, j in zip(*np.nonzero(first))]
        ax.add_collection(PolyCollection(cells, facecolors="none", edgecolors=DIVERGENCE, hatch="///",
                                         linewidths=0.0, zorder=2, gid="divergence-cells"))
        handles.append(Patch(facecolor="none", edgecolor=DIVERGENCE, hatch="///",
                             label="divergence first (q_D below q_F)"))
    if handles:
        legend(ax, handles, loc="upper right")
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    return out.encode(fig)
