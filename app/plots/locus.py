"""Root loci of the Eq. 14 system over a dynamic-pressure sweep (the paper's Figs. 7-8) and
their V-g / V-f presentation (damping and frequency of each branch against q or V).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from app.plots import checks
from app.plots.figure import (ALERT, DIVERGENCE, DPI, MARKERS, amount, color, frequency_unit, grid, legend, number,
                              output, output_doc, quantity, series_style)

#: Largest number of symbol levels along a root locus.
MAX_LEVELS = 400


def _interp_complex(q: np.ndarray, z: np.ndarray, qv: float) -> np.ndarray:
    """Roots of every branch at ``qv`` (linear in Re and Im between grid points)."""
    if q.size == 1:
        return z[0]
    i = int(np.searchsorted(q, qv))
    if i < q.size and math.isclose(q[i], qv, rel_tol=1e-9, abs_tol=1e-12 * max(1.0, abs(qv))):
        return z[i]
    if i > 0 and math.isclose(q[i - 1], qv, rel_tol=1e-9, abs_tol=1e-12 * max(1.0, abs(qv))):
        return z[i - 1]
    i = min(max(i, 1), q.size - 1)
    t = (qv - q[i - 1]) / (q[i] - q[i - 1])
    return z[i - 1] + t * (z[i] - z[i - 1])


def _symbol_levels(q: np.ndarray, step: float) -> np.ndarray:
    lo = math.ceil(q[0] / step - 1e-9)
    hi = math.floor(q[-1] / step + 1e-9)
    if hi - lo + 1 > MAX_LEVELS:
        raise ValueError(f"symbol_every: {step:g} gives {hi - lo + 1} symbol levels (at most {MAX_LEVELS})")
    return np.arange(lo, hi + 1) * step


#: Damping ratios of the constant-ζ rays drawn on a root locus.
ZETA_RAYS = (0.05, 0.1, 0.2, 0.3)
#: Smallest vertical distance (points) between two branch labels that sit side by side.
LABEL_GAP_PT = 11.0
#: Horizontal distance (points) below which two branch labels are side by side.
LABEL_WIDTH_PT = 24.0


def _events(values, name: str, n_parts: int) -> list[tuple]:
    """``[(q, ..., label)]`` from numbers or tuples of ``n_parts`` numbers and an optional label."""
    if values is None:
        return []
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise ValueError(f"{name}: must be a sequence")
    out = []
    for n, v in enumerate(values):
        if n_parts == 1 and not isinstance(v, Sequence):
            v = (v,)
        if isinstance(v, (str, bytes)) or not isinstance(v, Sequence) or len(v) not in (n_parts, n_parts + 1):
            raise ValueError(f"{name}[{n}]: must be {n_parts} number(s) and an optional label")
        try:
            nums = tuple(float(x) for x in v[:n_parts])
        except (TypeError, ValueError):
            raise ValueError(f"{name}[{n}]: must be {n_parts} number(s) and an optional label") from None
        if not all(math.isfinite(x) for x in nums):
            raise ValueError(f"{name}[{n}]: values must be finite")
        label = checks.text(v[n_parts], f"{name}[{n}][{n_parts}]", optional=True) if len(v) > n_parts else None
        out.append(nums + (label,))
    return out


def _view(z: np.ndarray, extra: np.ndarray, w_max: float | None) -> tuple[float, float, float, float]:
    """Data bounds (Re lo, Re hi, Im lo, Im hi) of the roots inside ``|Im| <= w_max``, 5 % margins.

    The real extent follows the oscillatory roots (and ``extra``): real roots (a pair split on the
    axis, a divergence running far into the right half-plane) would otherwise set the scale and
    squeeze the branches near the imaginary axis; they run off the view instead.  With no
    oscillatory root, every root sets it.
    """
    pts = np.concatenate([z.ravel(), extra.ravel()])
    pts = pts[np.isfinite(pts)]
    if w_max is not None:
        inside = pts[np.abs(pts.imag) <= w_max]
        pts = inside if inside.size else np.array([0j, 1j * w_max])
    zr = z.ravel()
    osc = np.concatenate([zr[np.isfinite(zr) & (zr.imag != 0.0)], extra.ravel()])
    if w_max is not None:
        osc = osc[np.abs(osc.imag) <= w_max]
    across = osc if osc.size >= 2 else pts
    x_lo, x_hi = float(across.real.min()), float(across.real.max())
    y_lo, y_hi = float(pts.imag.min()), float(pts.imag.max())
    if w_max is not None:
        y_hi = min(max(y_hi, 0.0), w_max)
    dx = max(x_hi - x_lo, 1e-12 * max(abs(x_lo), 1.0))
    dy = max(y_hi - y_lo, 1e-12 * max(abs(y_lo), 1.0))
    return x_lo - 0.05 * dx, x_hi + 0.05 * dx, y_lo - 0.05 * dy, y_hi + 0.05 * dy


def _zeta_rays(ax, zetas, x_lim, y_lim) -> None:
    """Lines of constant damping ratio ``ζ``: ``s = r (-ζ + i sqrt(1 - ζ^2))``, labelled near the top."""
    reach = 4.0 * max(abs(x_lim[0]), abs(x_lim[1]), abs(y_lim[0]), abs(y_lim[1]))
    for zeta in zetas:
        c, s_ = -zeta, math.sqrt(1.0 - zeta * zeta)
        ax.plot([0.0, reach * c], [0.0, reach * s_], color="0.55", lw=0.7, ls=(0, (4, 3)), zorder=0.5,
                gid=f"zeta-{zeta:g}")
        y = 0.97 * y_lim[1]
        x = y * c / s_
        if y > 0 and x_lim[0] < x < x_lim[1]:
            ax.text(x, y, f"ζ = {zeta:g}", fontsize=7, color="0.4", ha="right", va="top", rotation=0,
                    zorder=0.6, gid=f"zeta-label-{zeta:g}")


def _place_labels(fig, ax, anchors: list[tuple[int, str, complex]]) -> None:
    """Write each branch label next to its first point, stacked apart where points crowd (near the origin).

    Positions are taken after the figure's layout is done (in points), and
    labels that would overlap are moved up by :data:`LABEL_GAP_PT` with a
    leader line to their point.
    """
    if not anchors:
        return
    fig.draw_without_rendering()
    to_pt = 72.0 / fig.dpi
    xy = ax.transData.transform(np.array([[a[2].real, a[2].imag] for a in anchors])) * to_pt
    placed: list[tuple[float, float]] = []
    for n in np.argsort(xy[:, 1], kind="stable"):
        j, text, w0 = anchors[n]
        x, y = xy[n]
        y_text = y + 4.0
        for px, py in sorted(placed, key=lambda p: p[1]):
            if abs(px - x) < LABEL_WIDTH_PT and abs(py - y_text) < LABEL_GAP_PT:
                y_text = py + LABEL_GAP_PT
        placed.append((x, y_text))
        moved = y_text - y > 4.0 + 1e-9
        t = ax.annotate(text, xy=(w0.real, w0.imag), xytext=(5.0, y_text - y), textcoords="offset points",
                        fontsize=9, fontweight="bold", color=color(j), ha="left", va="bottom", zorder=5,
                        gid=f"label-{j + 1}",
                        arrowprops=dict(arrowstyle="-", color=color(j), lw=0.6, shrinkA=0, shrinkB=2)
                        if moved else None)
        t.set_in_layout(False)  # the axes keep the size the positions were computed for


@output_doc("(7.0, 5.5)")
def root_locus_plot(q, roots, *, branch_labels=None, symbol_every=None, q_marks=None, reference=None,
                    reference_label: str = "reference", hz: bool = False, q_unit: str = "",
                    flutter=None, divergence=None, omega_max=None, zeta_rays=ZETA_RAYS,
                    title: str | None = None, fmt: str = "svg", figsize=None, dpi: int = DPI) -> bytes:
    """Root loci ``Im(s)`` vs ``Re(s)`` of branches tracked along a q sweep.

    The presentation of the paper's Figs. 7-8: one line per branch of the
    Eq. 14 system matrix with variable dynamic pressure, symbols every
    ``symbol_every`` (e.g. every 0.5 psi), the mode number of each branch
    next to its first (``q = 0``) point (stacked apart with a leader line
    where first points crowd) and the imaginary axis -- where ``q_F`` is
    read as a branch crosses to the right at ``s = i omega_F`` -- drawn
    heavy, with the unstable half-plane lightly shaded and rays of constant
    damping ratio ``ζ`` from the origin.  Flutter points (``s = i omega_F``)
    and divergence points (a real root through ``s = 0``) have their own
    markers and legend entries.  Without a ``title`` the figure is titled
    ``"Root locus, q = q0 … q1 <q_unit>"``.

    Parameters
    ----------
    q : array_like, shape (n_q,)
        Dynamic pressures, finite and strictly increasing.
    roots : array_like, complex, shape (n_q, n_branches) or (n_q,)
        ``roots[i, j]`` is branch ``j`` at ``q[i]`` (rad/s), e.g.
        ``RootLocus.roots[:, RootLocus.structural()]``.  NaN leaves a gap.
    branch_labels : sequence of str or None, optional
        Text written next to each branch's first point; default the mode
        numbers ``"1" .. "n_branches"``.  A None entry writes nothing.
    symbol_every : float, optional
        Spacing ``Delta q`` of the symbols; symbols sit at every multiple of
        ``Delta q`` inside ``[q[0], q[-1]]`` (linear interpolation between
        tracked points), one marker shape per level with a legend entry
        (a single shape when there are more levels than shapes).
    q_marks : sequence of float, optional
        Further dynamic pressures marked on every branch with a star
        (e.g. the weighting ``q_d``), each inside ``[q[0], q[-1]]``.
    reference : tuple (q_ref, roots_ref), optional
        Reference roots drawn as separate ``+`` markers, e.g. p-k roots at
        the symbol dynamic pressures; ``roots_ref`` has shape
        ``(len(q_ref),)`` or ``(len(q_ref), m)``, NaN allowed.
    reference_label : str, optional
        Legend entry of the reference roots.
    hz : bool, optional
        Divide both axes by ``2 pi`` (Hz) instead of rad/s.
    q_unit : str, optional
        Unit appended to every q value in the legend (e.g. ``"psi"``).
    flutter : sequence of (q_F, omega_F) or (q_F, omega_F, label), optional
        Flutter crossings, ``omega_F`` in rad/s, marked at ``s = i omega_F``.
    divergence : sequence of q_D or (q_D, label), optional
        Divergence crossings (a real root through ``s = 0``), marked at the
        origin; the label names the structural mode whose static stiffness
        vanishes (e.g. ``"mode 1"``).
    omega_max : float, optional
        Frequency window (rad/s, like ``roots``): the view covers the roots
        with ``|Im(s)| <= omega_max`` only, so a far (e.g. fictitious-mass)
        branch does not squash the band of interest.
    zeta_rays : sequence of float, optional
        Damping ratios of the constant-ζ rays, each in (0, 1); empty for none.
    {output}

    Returns
    -------
    bytes
        The encoded image.  SVG ids: ``branch-<j>`` (1-based) per line,
        ``q-level-<l>`` per symbol level, ``q-mark-<i>``, ``reference``,
        ``label-<j>``, ``imaginary-axis``, ``flutter-<n>``,
        ``divergence-<n>``, ``zeta-<ζ>``.

    Examples
    --------
    >>> import numpy as np
    >>> q = np.linspace(0.0, 2.0, 41)
    >>> roots = np.stack([-0.2 - 0.5 * q + 1j * (30.0 + 2 * q),
    ...                   -0.3 + 0.6 * q + 1j * (45.0 - 3 * q)], axis=1)
    >>> svg = root_locus_plot(q, roots, symbol_every=0.5, q_unit="psi", flutter=[(0.5, 43.5)])
    >>> svg[:5]
    b'<?xml'
    """
    q = checks.vector(q, "q", increasing=True)
    q_unit = checks.text(q_unit, "q_unit")
    if title is None:
        title = f"Root locus, q = {number(q[0])} … {amount(q[-1], q_unit)}"
    out = output(fmt, title, figsize, dpi, (7.0, 5.5))
    z = checks.complex_columns(roots, "roots", q.size)
    n_b = z.shape[1]
    if not np.any(np.isfinite(z)):
        raise ValueError("roots: no finite root to plot")
    labels = checks.labels(branch_labels, n_b, "branch_labels", lambda j: str(j + 1))
    step = checks.positive(symbol_every, "symbol_every")
    levels = _symbol_levels(q, step) if step is not None else np.empty(0)
    marks = np.empty(0)
    if q_marks is not None:
        marks = checks.vector(np.atleast_1d(checks.numeric(q_marks, "q_marks")), "q_marks")
        if np.any((marks < q[0]) | (marks > q[-1])):
            raise ValueError(f"q_marks: values must lie inside the sweep [{q[0]:g}, {q[-1]:g}]")
    ref = checks.reference_curves(reference, complex_ok=True)
    reference_label = checks.text(reference_label, "reference_label")
    flut = _events(flutter, "flutter", 2)
    div = _events(divergence, "divergence", 1)
    w_max = checks.positive(omega_max, "omega_max")
    zetas = checks.vector(np.atleast_1d(checks.numeric(list(zeta_rays), "zeta_rays")), "zeta_rays", min_len=0) \
        if zeta_rays is not None else np.empty(0)
    if np.any((zetas <= 0.0) | (zetas >= 1.0)):
        raise ValueError("zeta_rays: damping ratios must lie in (0, 1)")
    scale, unit = frequency_unit(hz)

    fig, ax = out.axes()
    handles = []
    for j in range(n_b):
        w = z[:, j] * scale
        ax.plot(w.real, w.imag, zorder=2, gid=f"branch-{j + 1}", **series_style(j))

    if levels.size:
        distinct = levels.size <= len(MARKERS)
        for n, qv in enumerate(levels):
            w = _interp_complex(q, z, float(qv)) * scale
            label = f"q = {amount(qv, q_unit)}" if distinct else (
                f"every Δq = {amount(step, q_unit)}" if n == 0 else None)
            (h,) = ax.plot(w.real, w.imag, ls="none", marker=MARKERS[n] if distinct else "o", ms=5.5,
                           mfc="white", mec="black", mew=0.9, zorder=3, label=label, gid=f"q-level-{n + 1}")
            if label:
                handles.append(h)
    for n, qv in enumerate(marks):
        w = _interp_complex(q, z, float(qv)) * scale
        (h,) = ax.plot(w.real, w.imag, ls="none", marker="*", ms=11, mfc="gold", mec="black", mew=0.8,
                       zorder=4, label=f"q = {amount(qv, q_unit)}", gid=f"q-mark-{n + 1}")
        handles.append(h)
    if ref is not None:
        w = ref[1].ravel() * scale
        (h,) = ax.plot(w.real, w.imag, ls="none", marker="+", ms=7, mew=1.2, color="black",
                       zorder=4, label=reference_label, gid="reference")
        handles.append(h)
    for n, (qf, wf, lab) in enumerate(flut):
        text = f"flutter q_F = {amount(qf, q_unit)}, {amount(wf * scale, unit)}" + (f" ({lab})" if lab else "")
        (h,) = ax.plot([0.0], [wf * scale], ls="none", marker="o", ms=9, mfc="none", mec=ALERT, mew=1.8,
                       zorder=6, label=text, gid=f"flutter-{n + 1}")
        handles.append(h)
    for n, (qd, lab) in enumerate(div):
        text = f"divergence q_D = {amount(qd, q_unit)}" + (f" ({lab})" if lab else "")
        (h,) = ax.plot([0.0], [0.0], ls="none", marker="D", ms=8, mfc="none", mec=DIVERGENCE, mew=1.8,
                       zorder=6, label=text, gid=f"divergence-{n + 1}")
        handles.append(h)

    extra = np.array([0j] if div else [], complex)
    if flut:
        extra = np.concatenate([extra, 1j * np.array([f[1] for f in flut])])
    x_lo, x_hi, y_lo, y_hi = _view(z * scale, extra * scale, None if w_max is None else w_max * scale)
    # Keep the imaginary axis and a strip of the unstable half-plane in view.
    width = max(x_hi - x_lo, 1e-12)
    x_hi = max(x_hi, 0.06 * width)
    x_lo = min(x_lo, -0.06 * width)
    if div:
        height = max(y_hi - y_lo, 1e-12)
        y_lo = min(y_lo, -0.04 * height)
    ax.axvspan(0.0, x_hi, color=ALERT, alpha=0.06, lw=0, zorder=0, gid="unstable-region")
    ax.axvline(0.0, color="black", lw=1.6, zorder=1, gid="imaginary-axis")
    ax.axhline(0.0, color="0.6", lw=0.7, zorder=1)
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)
    zs = z * scale
    inside_y = np.isfinite(zs) & (zs.imag >= y_lo) & (zs.imag <= y_hi)
    if np.any(inside_y & ((zs.real < x_lo) | (zs.real > x_hi))):
        ax.text(0.01, 0.01, "roots beyond the view are cut off", transform=ax.transAxes, fontsize=7,
                color="0.4", ha="left", va="bottom", gid="view-clipped")
    _zeta_rays(ax, zetas, (x_lo, x_hi), (y_lo, y_hi))
    ax.set_xlabel(quantity("Re(s)", unit))
    ax.set_ylabel(quantity("Im(s)", unit))
    grid(ax, "0.9")
    if handles:
        legend(ax, handles, framealpha=0.9)
    anchors = []
    for j, lab in enumerate(labels):
        drawn = np.flatnonzero(np.isfinite(z[:, j]))
        if lab and drawn.size:
            w0 = z[drawn[0], j] * scale
            if y_lo <= w0.imag <= y_hi and x_lo <= w0.real <= x_hi:
                anchors.append((j, lab, w0))
    _place_labels(fig, ax, anchors)
    return out.encode(fig)


def _crossing_list(crossings) -> list[tuple[float, float, str | None]]:
    if crossings is None:
        return []
    if isinstance(crossings, (str, bytes)) or not isinstance(crossings, Sequence):
        raise ValueError("crossings: must be a sequence of (x, freq_hz) or (x, freq_hz, label) tuples")
    out = []
    for n, c in enumerate(crossings):
        if isinstance(c, (str, bytes)) or not isinstance(c, Sequence) or len(c) not in (2, 3):
            raise ValueError(f"crossings[{n}]: must be (x, freq_hz) or (x, freq_hz, label)")
        try:
            xc, fc = float(c[0]), float(c[1])
        except (TypeError, ValueError):
            raise ValueError(f"crossings[{n}]: x and freq_hz must be numbers") from None
        if not (math.isfinite(xc) and math.isfinite(fc)):
            raise ValueError(f"crossings[{n}]: x and freq_hz must be finite")
        label = checks.text(c[2], f"crossings[{n}][2]", optional=True) if len(c) == 3 else None
        out.append((xc, fc, label))
    return out


def _label_places(xs, ys, x_lim: tuple[float, float], y_span: float,
                  x_frac: float = 0.1) -> list[tuple[tuple[float, float], str]]:
    """Offset (points) and horizontal alignment of labels at ``(xs, ys)``, so that neighbours do not overlap.

    A label, about ``x_frac`` of the abscissa ``x_lim`` wide, goes right of its point, or left of
    it in the last sixth (it would leave the axes).  Where it would cover an earlier label on the
    same line (points within a tenth of ``y_span``), it moves a line further away from it: up when
    its point is the higher one (or level with it), down when it is the lower.
    """
    x_lo, x_hi = x_lim
    x_span = max(x_hi - x_lo, 0.0)
    w = x_frac * x_span
    placed: list[tuple[float, float, float, float]] = []  # label extent (from, to), point's y, offset
    out: list[tuple[tuple[float, float], str]] = []
    for x, y in zip(xs, ys):
        left = x_span > 0.0 and x - x_lo > 5.0 / 6.0 * x_span
        a, b = (x - w, x) if left else (x, x + w)
        dy = 5.0
        for _ in range(2 * len(placed) + 1):  # bounded: each step clears the labels of one line
            hit = [py for pa, pb, py, d in placed if d == dy and pa < b and a < pb and abs(y - py) <= 0.1 * y_span]
            if not hit:
                break
            dy = dy + 10.0 if all(y >= py for py in hit) or dy > 5.0 else dy - 20.0
        placed.append((a, b, y, dy))
        out.append(((-4.0 if left else 4.0, dy), "right" if left else "left"))
    return out


#: Behind the crossing labels of a V-g plot: they sit where the branches cross the zero line.
_LABEL_BOX = {"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8}


def _damping_limits(f: np.ndarray, g: np.ndarray, auto: tuple[float, float],
                    window: float | None) -> tuple[float, float]:
    """Damping-axis limits that keep the flutter region readable.

    A real root has zero frequency and a damping ratio of exactly +-1 (or an
    unbounded ``g``), and a pair about to split nears that too; drawn to scale
    they leave the crossings of the axis in a band a few pixels high.  So the
    axis spans the oscillatory points' damping and zero, with an 8 % margin,
    and at most ``[-window, window]``; whatever lies beyond runs off it.
    """
    lo, hi = auto
    fin = np.isfinite(g) & np.isfinite(f)
    osc = fin & (f > 0.0)
    if osc.any() and osc.sum() < fin.sum():
        lo_o, hi_o = min(float(g[osc].min()), 0.0), max(float(g[osc].max()), 0.0)
        pad = 0.08 * (hi_o - lo_o) if hi_o > lo_o else 0.05
        lo, hi = max(lo, lo_o - pad), min(hi, hi_o + pad)
    if window is not None:
        lo, hi = max(lo, -window), min(hi, window)
    return (lo, hi) if hi > lo else auto


@output_doc("(7.5, 6.5)")
def vg_plot(x, freq_hz, damping, *, xlabel: str = "q", branch_labels=None, crossings=None, divergence=None,
            damping_label: str = "damping ratio ζ", unstable: str = "below", damping_window: float | None = None,
            title: str | None = None,
            fmt: str = "svg", figsize=None, dpi: int = DPI) -> bytes:
    """V-g / V-f plot: damping and frequency of each branch against q or V.

    Two panels sharing the abscissa: damping on top with the zero line drawn
    heavy and the unstable side lightly shaded, frequency below; flutter
    crossings (circles) and divergence points (diamonds at zero frequency)
    are marked on both panels, joined by a dotted vertical line, each kind
    with its own legend entry.

    Parameters
    ----------
    x : array_like, shape (n,)
        Abscissa (dynamic pressure or airspeed), finite, strictly increasing.
    freq_hz : array_like, shape (n, n_branches) or (n,)
        Frequencies in Hz; NaN leaves a gap.
    damping : array_like, same shape as ``freq_hz``
        Damping of each branch in the caller's convention: the damping
        ratio ``zeta = -Re(lambda)/|lambda|`` of ``RootLocus.damping``
        (positive stable, ``unstable="below"``) or NASTRAN's
        ``g = 2 Re(lambda)/|Im(lambda)|`` (about ``-2 zeta``, positive
        unstable, ``unstable="above"``); NaN allowed.
    xlabel : str, optional
        Abscissa label with its unit, e.g. ``"q, psi"`` or ``"V, m/s"``.
    branch_labels : sequence of str, optional
        Legend entries; default ``"mode 1" ..``.
    crossings : sequence of tuples, optional
        Flutter crossings ``(x_c, f_c)`` or ``(x_c, f_c, label)`` (``q_F``
        or ``V_F`` and ``omega_F / 2 pi``), e.g. from
        :class:`app.numerics.stability.Crossing` records.
    divergence : sequence of x_D or (x_D, label), optional
        Divergence points (``q_D`` or ``V_D``): a real root through
        ``s = 0``, zero damping at zero frequency.
    damping_label : str, optional
        Ordinate label of the damping panel.
    unstable : {"below", "above"}, optional
        Side of the zero line that is unstable in the ``damping`` convention.
    damping_window : float, optional
        Largest ``|damping|`` the damping axis shows.  Either way the axis
        follows the oscillatory roots (nonzero frequency), so real roots at
        ``zeta = +-1`` run off it; a note in the panel says when a curve does.
    {output}

    Returns
    -------
    bytes
        The encoded image.  SVG ids: ``damping-<j>``, ``frequency-<j>``,
        ``crossing-<n>-damping``, ``crossing-<n>-frequency``,
        ``divergence-<n>-damping``, ``divergence-<n>-frequency``,
        ``unstable-damping``.

    Examples
    --------
    >>> import numpy as np
    >>> q = np.linspace(0.0, 3.0, 31)
    >>> f = np.stack([10 + q, 30 - 2 * q], axis=1)
    >>> g = np.stack([0.02 - 0.02 * q, 0.01 + 0.005 * q], axis=1)
    >>> vg_plot(q, f, g, xlabel="q, psi", crossings=[(1.0, 11.0)], divergence=[2.5], fmt="png")[:4]
    b'\\x89PNG'
    """
    out = output(fmt, title, figsize, dpi, (7.5, 6.5))
    x = checks.vector(x, "x", increasing=True)
    f = checks.columns(freq_hz, "freq_hz", x.size)
    g = checks.columns(damping, "damping", x.size)
    if g.shape != f.shape:
        raise ValueError(f"damping: shape {g.shape} differs from freq_hz {f.shape}")
    n_b = f.shape[1]
    labels = checks.labels(branch_labels, n_b, "branch_labels", lambda j: f"mode {j + 1}")
    cross = _crossing_list(crossings)
    div = _events(divergence, "divergence", 1)
    xlabel = checks.text(xlabel, "xlabel")
    damping_label = checks.text(damping_label, "damping_label")
    if unstable not in ("below", "above"):
        raise ValueError(f"unstable: must be 'below' or 'above', got {unstable!r}")
    if damping_window is not None and not (np.isfinite(damping_window) and damping_window > 0):
        raise ValueError(f"damping_window: must be positive, got {damping_window!r}")

    fig = out.figure()
    ax_g, ax_f = fig.subplots(2, 1, sharex=True)
    for j in range(n_b):
        ax_g.plot(x, g[:, j], label=labels[j], gid=f"damping-{j + 1}", **series_style(j))
        ax_f.plot(x, f[:, j], gid=f"frequency-{j + 1}", **series_style(j))
    ax_g.axhline(0.0, color="black", lw=1.4, zorder=1, gid="zero-damping")
    handles, names = ax_g.get_legend_handles_labels()
    x_lim = (float(x[0]), float(x[-1]))
    f_span = float(np.nanmax(f) - np.nanmin(f)) if np.isfinite(f).any() else 0.0
    # The damping panel's labels ("flutter 12702") are about a fifth of the axes wide.
    on_axis = _label_places([c[0] for c in cross], [0.0] * len(cross), x_lim, 1.0, x_frac=0.22)
    on_freq = _label_places([c[0] for c in cross], [c[1] for c in cross], x_lim, f_span)
    for n, (xc, fc, lab) in enumerate(cross):
        for ax in (ax_g, ax_f):
            ax.axvline(xc, color=ALERT, lw=0.9, ls=":", zorder=1)
        for ax, y, part in ((ax_g, 0.0, "damping"), (ax_f, fc, "frequency")):
            (h,) = ax.plot([xc], [y], ls="none", marker="o", ms=7, mfc="none", mec=ALERT, mew=1.5,
                           zorder=4, gid=f"crossing-{n + 1}-{part}")
        (off_g, ha_g), (off_f, ha_f) = on_axis[n], on_freq[n]
        ax_g.annotate(lab if lab else number(xc), xy=(xc, 0.0), xytext=off_g, textcoords="offset points",
                      ha=ha_g, fontsize=8, color=ALERT, bbox=_LABEL_BOX, gid=f"crossing-{n + 1}-label")
        ax_f.annotate(amount(fc, "Hz"), xy=(xc, fc), xytext=off_f, textcoords="offset points", ha=ha_f,
                      fontsize=8, color=ALERT, bbox=_LABEL_BOX)
        if n == 0:
            handles.append(h)
            names.append("flutter")
    div_places = _label_places([d[0] for d in div], [0.0] * len(div), x_lim, 1.0)
    for n, (xd, lab) in enumerate(div):
        for ax in (ax_g, ax_f):
            ax.axvline(xd, color=DIVERGENCE, lw=0.9, ls="--", zorder=1)
        for ax, part in ((ax_g, "damping"), (ax_f, "frequency")):
            (h,) = ax.plot([xd], [0.0], ls="none", marker="D", ms=7, mfc="none", mec=DIVERGENCE, mew=1.5,
                           zorder=4, clip_on=False, gid=f"divergence-{n + 1}-{part}")
        (dx, dy), ha_d = div_places[n]
        ax_g.annotate(lab if lab else number(xd), xy=(xd, 0.0), xytext=(dx, -6.0 - dy), textcoords="offset points",
                      ha=ha_d, fontsize=8, color=DIVERGENCE, bbox=_LABEL_BOX, gid=f"divergence-{n + 1}-label")
        if n == 0:
            handles.append(h)
            names.append("divergence")
    ax_g.autoscale_view()
    lo, hi = _damping_limits(f, g, ax_g.get_ylim(), damping_window)
    if np.any((g < lo) | (g > hi)):
        ax_g.text(0.01, 0.02, "roots beyond the axis are cut off", transform=ax_g.transAxes, fontsize=7,
                  color="0.4", ha="left", va="bottom", gid="damping-clipped")
    span = (lo, 0.0) if unstable == "below" else (0.0, hi)
    if span[1] > span[0]:
        ax_g.axhspan(*span, color=ALERT, alpha=0.06, lw=0, zorder=0, gid="unstable-damping")
    ax_g.set_ylim(lo, hi)
    ax_g.set_ylabel(damping_label)
    ax_f.set_ylabel(quantity("frequency", "Hz"))
    ax_f.set_xlabel(xlabel)
    ax_f.set_ylim(bottom=min(0.0, ax_f.get_ylim()[0]) if div else None)
    for ax in (ax_g, ax_f):
        grid(ax, "0.9")
    if any(names):
        legend(fig, handles, names, loc="outside right upper")
    return out.encode(fig)
