"""Tabulated generalized aerodynamic force terms ``Q(ik)`` (Eq. 12) against their rational
function approximation ``Q~(ik)`` (Eq. 13), in the complex plane or against reduced frequency k.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.lines import Line2D

from app.plots import checks
from app.plots.figure import COLORS, DPI, LINE_WIDTH, grid, legend, number, output, output_doc

#: Largest number of subplots of :func:`rfa_fit_plot`.
MAX_TERMS = 16


def _gaf_stack(a, name: str, n_k: int | None, shape: tuple[int, int] | None, what: str) -> np.ndarray:
    Q = checks.numeric(a, name, complex_ok=True)
    if Q.ndim != 3:
        raise ValueError(f"{name}: must have shape (n_k, n_rows, n_cols), got {Q.shape}")
    if n_k is not None and Q.shape[0] != n_k:
        raise ValueError(f"{name}: needs {n_k} matrices (one per {what}), got {Q.shape[0]}")
    if shape is not None and Q.shape[1:] != shape:
        raise ValueError(f"{name}: matrices of shape {Q.shape[1:]} differ from Q_tab {shape}")
    checks.finite(Q, name, allow_nan=False)
    return Q


def _term_pairs(terms, shape: tuple[int, int]) -> list[tuple[int, int]]:
    if isinstance(terms, (str, bytes)) or not isinstance(terms, Sequence) or not terms:
        raise ValueError("terms: must be a non-empty sequence of (row, column) pairs")
    if len(terms) > MAX_TERMS:
        raise ValueError(f"terms: at most {MAX_TERMS} terms per plot, got {len(terms)}")
    pairs = []
    for n, t in enumerate(terms):
        if isinstance(t, (str, bytes)) or not isinstance(t, Sequence) or len(t) != 2 or not all(
                isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in t):
            raise ValueError(f"terms[{n}]: must be a (row, column) pair of integers")
        i, j = int(t[0]), int(t[1])
        if not (0 <= i < shape[0] and 0 <= j < shape[1]):
            raise ValueError(f"terms[{n}]: ({i}, {j}) outside the {shape[0]} x {shape[1]} GAF matrices")
        pairs.append((i, j))
    return pairs


def _curves(style: str) -> list[tuple[str, str, dict, dict]]:
    """(id part, legend prefix, fit line style, tabulated marker style) of each curve drawn per term."""
    if style == "argand":
        return [("", "", dict(color=COLORS[0]), dict(marker="o", mec="black"))]
    return [("re-", "Re ", dict(color=COLORS[0]), dict(marker="o", mec=COLORS[0])),
            ("im-", "Im ", dict(color=COLORS[1], ls="--"), dict(marker="s", mec=COLORS[1]))]


@output_doc("3.3 in per column and 2.9 in per row (up to three columns)")
def rfa_fit_plot(k, Q_tab, Q_fit, terms, *, k_fine=None, style: str = "argand",
                 title: str | None = None, fmt: str = "svg", figsize=None, dpi: int = DPI) -> bytes:
    """Tabulated GAF terms against their rational approximation, one subplot per term.

    Compares ``Q(ik)`` of Eq. 12 (markers) with ``Q~(ik)`` of Eq. 13
    (line), either in the complex plane (``style="argand"``, ``k`` written
    at the first and last tabulated points) or as real and imaginary parts
    against ``k`` (``style="k"``).

    Parameters
    ----------
    k : array_like, shape (n_k,)
        Tabulated reduced frequencies, finite, non-negative, strictly
        increasing.
    Q_tab : array_like, complex, shape (n_k, n_rows, n_cols)
        Tabulated GAF matrices (internal sign of Eq. 14), finite.
    Q_fit : callable or array_like
        Either a function of reduced frequency returning the approximation
        with shape ``(len(k_eval), n_rows, n_cols)`` (e.g.
        ``RationalApproximation.evaluate``), evaluated on ``k_fine``; or the
        approximation already evaluated on ``k_fine`` (or on ``k`` when
        ``k_fine`` is None).
    terms : sequence of (int, int)
        0-based ``(row, column)`` indices of the terms to plot (at most 16),
        as in the API's ``terms`` parameter and the ``Q_b[k, i, j]`` arrays;
        subplot titles and SVG ids use the same 0-based numbers, ``Q[0,0]``
        for ``(0, 0)``.
    k_fine : array_like, shape (n_fine,), optional
        Reduced frequencies of the fitted curve; default 201 points from 0
        to ``max(k)`` for a callable ``Q_fit``.
    style : {"argand", "k"}, optional
        Complex-plane or real/imaginary-vs-k presentation.
    {output}

    Returns
    -------
    bytes
        The encoded image.  SVG ids: ``fit-<i>-<j>`` and ``tab-<i>-<j>``
        (0-based, argand) or ``fit-re-<i>-<j>``, ``fit-im-<i>-<j>``,
        ``tab-re-<i>-<j>``, ``tab-im-<i>-<j>`` (``style="k"``).

    Examples
    --------
    >>> import numpy as np
    >>> k = np.linspace(0.0, 1.5, 14)
    >>> def Q(kk):
    ...     kk = np.atleast_1d(kk)
    ...     return (1.0 + 1j * kk / (1j * kk + 0.3))[:, None, None] * np.ones((1, 2, 2))
    >>> rfa_fit_plot(k, Q(k), Q, terms=[(0, 0), (1, 0)])[:5]
    b'<?xml'
    """
    k = checks.vector(k, "k", increasing=True)
    if k[0] < 0.0:
        raise ValueError("k: reduced frequencies must be non-negative")
    Qt = _gaf_stack(Q_tab, "Q_tab", k.size, None, "k")
    shape = Qt.shape[1:]
    kf = None
    if k_fine is not None:
        kf = checks.vector(k_fine, "k_fine", increasing=True)
        if kf[0] < 0.0:
            raise ValueError("k_fine: reduced frequencies must be non-negative")
    if callable(Q_fit):
        if kf is None:
            kf = np.linspace(0.0, float(k[-1]), 201)
        Qf = _gaf_stack(Q_fit(kf), "Q_fit", kf.size, shape, "k_fine")
    else:
        if kf is None:
            kf = k
        Qf = _gaf_stack(Q_fit, "Q_fit", kf.size, shape, "k_fine" if k_fine is not None else "k")
    pairs = _term_pairs(terms, shape)
    if style not in ("argand", "k"):
        raise ValueError(f"style: must be 'argand' or 'k', got {style!r}")
    n_t = len(pairs)
    ncols = 2 if n_t == 4 else min(3, n_t)
    nrows = math.ceil(n_t / ncols)
    out = output(fmt, title, figsize, dpi, (3.3 * ncols + 0.2, 2.9 * nrows + 0.5))

    curves = _curves(style)
    fig = out.figure()
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False).ravel())
    for n, (i, j) in enumerate(pairs):
        ax = axes[n]
        tag = f"{i}-{j}"
        yt, yf = Qt[:, i, j], Qf[:, i, j]
        if style == "argand":
            fits, tabs = [(yf.real, yf.imag)], [(yt.real, yt.imag)]
        else:
            fits, tabs = [(kf, yf.real), (kf, yf.imag)], [(k, yt.real), (k, yt.imag)]
        for (part, _, line, _), (x, y) in zip(curves, fits):
            ax.plot(x, y, lw=LINE_WIDTH, gid=f"fit-{part}{tag}", **line)
        for (part, _, _, mark), (x, y) in zip(curves, tabs):
            ax.plot(x, y, ls="none", ms=4.5, mfc="none", mew=0.9, gid=f"tab-{part}{tag}", **mark)
        if style == "argand":
            for idx in {0, k.size - 1}:
                ax.annotate(f"k={number(k[idx])}", xy=(yt[idx].real, yt[idx].imag), xytext=(4, 4),
                            textcoords="offset points", fontsize=7, color="0.25")
            ax.set_xlabel("Re Q")
            ax.set_ylabel("Im Q")
        else:
            ax.set_xlabel("k")
        ax.margins(0.08)
        ax.set_title(f"Q[{i},{j}]", fontsize=10)
        grid(ax)
    for ax in axes[n_t:]:
        ax.set_visible(False)
    handles = []
    for _, name, line, mark in curves:
        handles += [Line2D([], [], ls="none", mfc="none", label=f"{name}tabulated", **mark),
                    Line2D([], [], lw=LINE_WIDTH, label=f"{name}approximation", **line)]
    legend(fig, handles, loc="outside lower center", ncols=len(handles))
    return out.encode(fig)
