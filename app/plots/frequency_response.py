"""Frequency responses as a Bode diagram: magnitude in dB and unwrapped phase in degrees against
frequency (rad/s or Hz) on a logarithmic axis, one line per transfer function.
"""

from __future__ import annotations

import numpy as np
from matplotlib.ticker import FuncFormatter, MaxNLocator

from app.plots import checks
from app.plots.figure import (ALERT, DIVERGENCE, DPI, amount, frequency_unit, grid, legend, number, output,
                              output_doc, quantity, scales, series_style)


def _unwrapped_phase_deg(h: np.ndarray) -> np.ndarray:
    out = np.full(h.shape, np.nan)
    ok = np.isfinite(h) & (h != 0)
    if np.any(ok):
        out[ok] = np.degrees(np.unwrap(np.angle(h[ok])))
    return out


_MARGIN_KEYS = ("gain_margin_db", "phase_margin_deg", "phase_crossover_rad_s", "gain_crossover_rad_s")


def _margins(margins) -> dict[str, float | None]:
    if not isinstance(margins, dict) or not set(margins) <= set(_MARGIN_KEYS):
        raise ValueError(f"margins: must be a dict with keys among {_MARGIN_KEYS}")
    out: dict[str, float | None] = {}
    for k in _MARGIN_KEYS:
        v = margins.get(k)
        if v is not None:
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"margins: {k} must be a number or None") from None
        out[k] = v if v is not None and np.isfinite(v) else None
    return out


def _draw_margins(ax_m, ax_p, w: np.ndarray, L: np.ndarray, m: dict, scale: float, unit: str) -> list:
    """Gain margin at the phase crossover, phase margin at the gain crossover, on the loop's curves."""
    handles = []
    gm, w_pc = m["gain_margin_db"], m["phase_crossover_rad_s"]
    if gm is not None and w_pc is not None:
        ax_m.plot([w_pc * scale] * 2, [0.0, -gm], color=ALERT, lw=2.0, zorder=5, gid="gain-margin",
                  label=f"gain margin {number(gm)} dB at {amount(w_pc * scale, unit)}")
        handles.append(ax_m.lines[-1])
    pm, w_gc = m["phase_margin_deg"], m["gain_crossover_rad_s"]
    if pm is not None and w_gc is not None:
        phase = _unwrapped_phase_deg(L)
        ok = np.isfinite(phase)
        phi = float(np.interp(np.log(w_gc), np.log(w[ok]), phase[ok]))
        ref = phi - pm  # the -180 deg (mod 360) line the margin is measured from
        ax_p.axhline(ref, color="0.4", lw=0.8, ls="--", zorder=1, gid="phase-reference")
        ax_p.plot([w_gc * scale] * 2, [ref, phi], color=DIVERGENCE, lw=2.0, zorder=5, gid="phase-margin",
                  label=f"phase margin {number(pm)}° at {amount(w_gc * scale, unit)}")
        handles.append(ax_p.lines[-1])
    if handles:
        ax_m.axhline(0.0, color="0.4", lw=0.8, ls="--", zorder=1, gid="zero-db")
    return handles


@output_doc("(7.0, 6.0)")
def bode_plot(omega, H, *, labels=None, hz: bool = False, loop=None, margins=None, title: str | None = None,
              fmt: str = "svg", figsize=None, dpi: int = DPI) -> bytes:
    """Bode diagram: magnitude (dB) and unwrapped phase (deg) against frequency.

    With ``loop`` the return ratio ``L(i omega)`` of a single loop is drawn
    heavy in black, and with ``margins`` its gain margin (a red bar from
    0 dB down to ``-GM`` at the phase crossover) and phase margin (a bar
    from the -180° line, mod 360°, to the phase of ``L`` at the gain
    crossover), each with a legend entry.

    Parameters
    ----------
    omega : array_like, shape (n,)
        Frequencies in rad/s, positive, finite, strictly increasing.
    H : array_like, complex, shape (n,) or (n, m)
        Frequency responses, one column per transfer function; NaN leaves a
        gap, zeros leave a gap in the magnitude (``-inf`` dB).
    labels : sequence of str, optional
        Legend entries; default no legend for one response, ``"H1" ..``
        otherwise.
    hz : bool, optional
        Abscissa in Hz (``omega / 2 pi``) instead of rad/s.
    loop : array_like, complex, shape (n,), optional
        Return ratio ``L(i omega)`` of a single loop (negative feedback).
    margins : dict, optional
        ``gain_margin_db``, ``phase_margin_deg``, ``phase_crossover_rad_s``,
        ``gain_crossover_rad_s`` (None or non-finite: not drawn), e.g. from
        :func:`app.numerics.control.loop_margins`; needs ``loop``.
    {output}

    Returns
    -------
    bytes
        The encoded image.  SVG ids: ``magnitude-<j>``, ``phase-<j>``,
        ``loop-magnitude``, ``loop-phase``, ``gain-margin``, ``phase-margin``.

    Examples
    --------
    >>> import numpy as np
    >>> w = np.logspace(-1, 2, 61)
    >>> bode_plot(w, 1.0 / (1.0 + 1j * w), fmt="png")[:4]
    b'\\x89PNG'
    """
    out = output(fmt, title, figsize, dpi, (7.0, 6.0))
    w = checks.vector(omega, "omega", increasing=True, positive=True)
    Hc = checks.complex_columns(H, "H", w.size)
    m = Hc.shape[1]
    names = checks.labels(labels, m, "labels", (lambda j: None) if m == 1 else (lambda j: f"H{j + 1}"))
    L = None if loop is None else checks.complex_columns(loop, "loop", w.size)[:, 0]
    mg = None if margins is None else _margins(margins)
    if mg is not None and L is None:
        raise ValueError("margins: need the loop's return ratio (loop=) to draw on")
    scale, unit = frequency_unit(hz)

    fig = out.figure()
    ax_m, ax_p = fig.subplots(2, 1, sharex=True)
    scales(ax_m, log_x=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        mag = 20.0 * np.log10(np.abs(Hc))
    mag[~np.isfinite(mag)] = np.nan
    for j in range(m):
        ax_m.plot(w * scale, mag[:, j], label=names[j], gid=f"magnitude-{j + 1}", **series_style(j))
        ax_p.plot(w * scale, _unwrapped_phase_deg(Hc[:, j]), gid=f"phase-{j + 1}", **series_style(j))
    extra = []
    if L is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            mag_L = 20.0 * np.log10(np.abs(L))
        mag_L[~np.isfinite(mag_L)] = np.nan
        (h,) = ax_m.plot(w * scale, mag_L, color="black", lw=1.8, label="loop L (return ratio)",
                         gid="loop-magnitude", zorder=4)
        ax_p.plot(w * scale, _unwrapped_phase_deg(L), color="black", lw=1.8, gid="loop-phase", zorder=4)
        extra.append(h)
        if mg is not None:
            extra += _draw_margins(ax_m, ax_p, w, L, mg, scale, unit)
    ax_p.yaxis.set_major_locator(MaxNLocator(nbins=8, steps=[1, 1.5, 3, 4.5, 9, 10]))
    ax_p.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}".replace("-", "\u2212")))
    ax_m.set_ylabel(quantity("magnitude", "dB"))
    ax_p.set_ylabel(quantity("phase", "deg"))
    ax_p.set_xlabel(quantity("frequency" if hz else "ω", unit))
    for ax in (ax_m, ax_p):
        grid(ax, which="both")
    handles = [ln for ln, name in zip(ax_m.lines, names) if name] + extra
    if handles:
        legend(ax_m, handles)
    return out.encode(fig)
