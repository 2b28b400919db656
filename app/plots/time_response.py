"""Time responses: stacked time histories, one panel per group of signals (e.g. sensor outputs,
control-surface deflections), against time in seconds.
"""

from __future__ import annotations

import numpy as np

from app.plots.figure import DPI, legend, output, output_doc, quantity, series_style


@output_doc("7.0 wide, 2.4 per panel plus 0.6 high")
def time_history_plot(t, series, *, labels, ylabels, t_unit: str = "s", title: str | None = None,
                      fmt: str = "svg", figsize=None, dpi: int = DPI) -> bytes:
    """Stacked time histories, one panel per group (e.g. sensor outputs, surface deflections).

    Parameters
    ----------
    t : array_like, shape (n,)
        Time in ``t_unit``; finite, strictly increasing.
    series : sequence of array_like, each shape (n,) or (n, m)
        One panel per entry.
    labels : sequence of sequence of str
        Legend entries per panel.
    ylabels : sequence of str
        Ordinate label per panel, with its unit (e.g. ``"deflection δ, rad"``).
    t_unit : str, optional
        Unit of ``t`` on the time axis.
    {output}

    Returns
    -------
    bytes
        The encoded image.  SVG ids: ``series-<panel>-<j>`` (0-based).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 1, 11)
    >>> time_history_plot(t, [np.sin(t)], labels=[["y"]], ylabels=["y"], fmt="png")[:4]
    b'\\x89PNG'
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("t: must be finite and strictly increasing")
    if not series or len(labels) != len(series) or len(ylabels) != len(series):
        raise ValueError("series: need one labels and ylabels entry per panel")
    out = output(fmt, title, figsize, dpi, (7.0, 2.4 * len(series) + 0.6))
    fig = out.figure()
    axes = fig.subplots(len(series), 1, sharex=True, squeeze=False)[:, 0]
    for j, (ax, ys, labs, yl) in enumerate(zip(axes, series, labels, ylabels)):
        y = np.asarray(ys, dtype=float)
        y = y[:, None] if y.ndim == 1 else y
        if y.shape[0] != t.size:
            raise ValueError(f"series[{j}]: {y.shape[0]} samples for {t.size} times")
        for i in range(y.shape[1]):
            ax.plot(t, y[:, i], label=labs[i] if i < len(labs) else None, gid=f"series-{j}-{i}",
                    **series_style(i))
        ax.set_ylabel(yl)
        ax.grid(True, alpha=0.3)
        if y.shape[1] > 1 or labs:
            legend(ax)
    axes[-1].set_xlabel(quantity("time t", t_unit))
    return out.encode(fig)
