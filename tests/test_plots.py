"""Plots: valid PNG/SVG, data drawn where it belongs, reproducible bytes, validation, threads.

Geometry is checked on the SVG output: every data-carrying artist has a
stable id, its vertices are in page points, and the map from data to page
coordinates of one axes is affine (in log10 for logarithmic axes).  An
affine map fitted to the drawn lines must reproduce the closed-form data
the lines were made from, and markers (symbols, crossings, flags) must land
where the same map sends their closed-form positions.  SVG numbers carry six
decimals, so a correct drawing fits to ~1e-5 pt; 1e-3 pt is the tolerance.
"""

from __future__ import annotations

import io
import re
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor

import matplotlib.colors as mcolors
import matplotlib.image as mimage
import numpy as np
import pytest

from app import plots

NS = {"svg": "http://www.w3.org/2000/svg"}
XLINK = "{http://www.w3.org/1999/xlink}href"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
TOL_PT = 1e-3  # SVG coordinates are written with 6 decimals


# ---------------------------------------------------------------------------
# SVG / PNG reading helpers
# ---------------------------------------------------------------------------
def svg_root(data: bytes) -> ET.Element:
    assert data.startswith(b"<?xml")
    return ET.fromstring(data)


def group(root: ET.Element, gid: str) -> ET.Element:
    found = root.findall(f".//svg:g[@id='{gid}']", NS)
    assert len(found) == 1, f"expected one group {gid!r}, found {len(found)}"
    return found[0]


def group_ids(root: ET.Element, prefix: str) -> list[str]:
    return [g.get("id") for g in root.iter(f"{{{NS['svg']}}}g") if (g.get("id") or "").startswith(prefix)]


def path_segments(g: ET.Element) -> list[np.ndarray]:
    """Vertices of the (single) path of a line group, split at move-to commands."""
    paths = g.findall("svg:path", NS)
    assert len(paths) == 1
    segs, cur = [], []
    for cmd, nums in re.findall(r"([MLz])([^MLz]*)", paths[0].get("d")):
        if cmd == "M" and cur:
            segs.append(np.array(cur))
            cur = []
        v = [float(t) for t in nums.split()]
        if v:
            cur.append(v)
    if cur:
        segs.append(np.array(cur))
    return segs


def path_xy(g: ET.Element) -> np.ndarray:
    segs = path_segments(g)
    assert len(segs) == 1
    return segs[0]


def uses_xy(g: ET.Element) -> np.ndarray:
    return np.array([[float(u.get("x")), float(u.get("y"))] for u in g.iter(f"{{{NS['svg']}}}use")])


def texts(root: ET.Element) -> list[str]:
    return ["".join(t.itertext()) for t in root.iter(f"{{{NS['svg']}}}text")]


def text_in(root: ET.Element, gid: str) -> tuple[str, np.ndarray]:
    t = group(root, gid).find("svg:text", NS)
    return "".join(t.itertext()), np.array([float(t.get("x")), float(t.get("y"))])


class Affine:
    """Per-axis affine map data -> page fitted by least squares."""

    def __init__(self, data: np.ndarray, page: np.ndarray):
        A = np.column_stack([data, np.ones_like(data)])
        self.coef, *_ = np.linalg.lstsq(A, page, rcond=None)
        self.residual = float(np.max(np.abs(A @ self.coef - page)))

    def __call__(self, v):
        return self.coef[0] * np.asarray(v, dtype=float) + self.coef[1]


def fit_xy(data_xy: np.ndarray, page_xy: np.ndarray) -> tuple[Affine, Affine]:
    fx, fy = Affine(data_xy[:, 0], page_xy[:, 0]), Affine(data_xy[:, 1], page_xy[:, 1])
    assert fx.residual < TOL_PT and fy.residual < TOL_PT, (fx.residual, fy.residual)
    assert fx.coef[0] > 0 and fy.coef[0] < 0  # x to the right, y up (SVG y runs down)
    return fx, fy


def png_image(data: bytes) -> np.ndarray:
    assert data.startswith(PNG_MAGIC)
    return mimage.imread(io.BytesIO(data), format="png")


def colour_pixels(img: np.ndarray, colour: str, tol: float = 0.03) -> int:
    rgb = np.array(mcolors.to_rgb(colour))
    return int(np.sum(np.all(np.abs(img[..., :3] - rgb) < tol, axis=-1)))


def assert_unique_ids(root: ET.Element) -> None:
    ids = [e.get("id") for e in root.iter() if e.get("id")]
    assert len(ids) == len(set(ids))


# ---------------------------------------------------------------------------
# closed-form data sets
# ---------------------------------------------------------------------------
Q = np.linspace(0.0, 2.0, 33)  # step 1/16: the 0.5 psi symbol levels are grid points
Q_COARSE = np.linspace(0.0, 2.0, 30)  # 0.5, 1.0, 1.5 are NOT grid points here


def locus_roots(q):
    """Three branches linear in q (linear interpolation between grid points is exact)."""
    q = np.asarray(q)[:, None]
    re0 = np.array([-0.5, -1.0, -2.0])
    im0 = np.array([20.0, 45.0, 70.0])
    return re0 - np.array([1.0, -0.8, 0.5]) * q + 1j * (im0 + np.array([3.0, -4.0, 1.0]) * q)


def vg_data():
    x = np.linspace(0.0, 3.0, 31)
    f = np.column_stack([10.0 + x, 30.0 - 2.0 * x])
    g = np.column_stack([0.02 - 0.02 * x, 0.01 + 0.005 * x])  # branch 1 crosses g = 0 at x = 1
    return x, f, g


def gaf(k):
    """2 x 3 GAF terms A + B ik / (ik + beta): one-lag closed form."""
    k = np.atleast_1d(np.asarray(k, dtype=float))
    A = np.array([[1.0, -0.5, 0.2], [0.3, 2.0, -1.0]])
    B = np.array([[0.5, 1.0, -0.3], [-0.7, 0.4, 0.9]])
    s = 1j * k[:, None, None]
    return A + B * s / (s + 0.3)


T_HIST = np.linspace(0.0, 2.0, 41)
K_TAB = np.linspace(0.0, 1.5, 16)
K_FINE = np.linspace(0.0, 1.5, 61)  # contains every tabulated k (step 0.025 vs 0.1)

CASES = {
    "root_locus": lambda fmt: plots.root_locus_plot(
        Q, locus_roots(Q), symbol_every=0.5, q_marks=[1.2], reference=(Q[::8], locus_roots(Q[::8])),
        q_unit="psi", title="locus", fmt=fmt),
    "vg": lambda fmt: plots.vg_plot(*vg_data(), xlabel="q, psi", crossings=[(1.0, 11.0)], fmt=fmt),
    "frequencies": lambda fmt: plots.frequencies_vs_parameter_plot(
        np.logspace(2, 5, 7), np.column_stack([np.full(7, 7.0), np.linspace(3, 15, 7)]),
        reference=(np.logspace(2, 5, 4), np.column_stack([np.full(4, 7.1), np.linspace(3, 15, 4)])),
        parameter_name="k_θ, lb-in/rad", log_x=True, fmt=fmt),
    "boundary": lambda fmt: plots.flutter_boundary_plot(
        np.linspace(0.1, 1.0, 10), np.r_[np.nan, 1.5 + np.linspace(0.2, 1.0, 9)],
        omega_F_hz=np.linspace(10, 30, 10), parameter_name="k_θ / k_θ0", fmt=fmt),
    "rfa": lambda fmt: plots.rfa_fit_plot(K_TAB, gaf(K_TAB), gaf, [(0, 0), (1, 2)], k_fine=K_FINE, fmt=fmt),
    "fm_error": lambda fmt: plots.fm_error_plot(
        np.arange(3, 15), np.column_stack([30.0 / np.arange(3, 15) ** 2, -50.0 / np.arange(3, 15)]),
        labels=["mode 2", "mode 4"], xlabel="number of modes", tolerance=2.0, fmt=fmt),
    "sweep": lambda fmt: plots.sweep_2d_plot(
        np.linspace(1.0, 2.0, 6), np.logspace(2, 4, 5),
        np.linspace(1.0, 2.0, 6)[:, None] + np.log10(np.logspace(2, 4, 5))[None, :],
        names=("k_1", "k_θ"), zlabel="q_F, psi", log_y=True, fmt=fmt),
    "bode": lambda fmt: plots.bode_plot(np.logspace(-1, 2, 61), 1.0 / (1.0 + 1j * np.logspace(-1, 2, 61)),
                                        fmt=fmt),
    "time": lambda fmt: plots.time_history_plot(
        T_HIST, [np.sin(2.0 * T_HIST), np.column_stack([T_HIST, 0.5 - T_HIST**2])],
        labels=[["y1"], ["delta1", "delta2"]], ylabels=["sensors", "deflections"], title="response", fmt=fmt),
}


# ---------------------------------------------------------------------------
# every function: valid PNG of the requested size, valid SVG, reproducible
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rendered():
    return {(name, fmt): fn(fmt) for name, fn in CASES.items() for fmt in plots.FORMATS}


@pytest.mark.parametrize("name", sorted(CASES))
def test_png_valid_and_reproducible(name, rendered):
    data = rendered[(name, "png")]
    img = png_image(data)
    assert img.ndim == 3 and img.shape[2] == 4
    assert img[..., :3].std() > 0.05  # not a blank canvas
    assert b"Software" not in data and b"matplotlib" not in data.lower()
    assert CASES[name]("png") == data


@pytest.mark.parametrize("name", sorted(CASES))
def test_svg_valid_and_reproducible(name, rendered):
    data = rendered[(name, "svg")]
    root = svg_root(data)
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    assert_unique_ids(root)
    assert b"<dc:date>" not in data and b"Matplotlib v" not in data
    assert CASES[name]("svg") == data


def test_png_size_follows_figsize_and_dpi():
    q = np.linspace(0.0, 1.0, 5)
    img = png_image(plots.root_locus_plot(q, -0.1 + 1j * (1 + q), fmt="png", figsize=(4.0, 3.0), dpi=50))
    assert img.shape == (150, 200, 4)
    img = png_image(plots.bode_plot(np.logspace(0, 1, 5), np.ones(5), fmt="png"))
    assert img.shape == (600, 700, 4)  # default 7 x 6 in at 100 dpi


def test_fmt_is_case_insensitive_and_media_types():
    q = np.linspace(0.0, 1.0, 5)
    assert plots.root_locus_plot(q, 1j * (1 + q), fmt="PNG").startswith(PNG_MAGIC)
    assert plots.MEDIA_TYPES == {"png": "image/png", "svg": "image/svg+xml"}


# ---------------------------------------------------------------------------
# 1. root locus
# ---------------------------------------------------------------------------
def test_root_locus_geometry_symbols_and_mode_numbers(rendered):
    root = svg_root(rendered[("root_locus", "svg")])
    z = locus_roots(Q)
    assert sorted(group_ids(root, "branch-")) == ["branch-1", "branch-2", "branch-3"]
    page = np.vstack([path_xy(group(root, f"branch-{j + 1}")) for j in range(3)])
    assert page.shape == (3 * Q.size, 2)  # every tracked point drawn
    fx, fy = fit_xy(np.column_stack([z.T.ravel().real, z.T.ravel().imag]), page)

    # Symbols every 0.5 psi over [0, 2]: five levels, one per branch each.
    levels = [0.0, 0.5, 1.0, 1.5, 2.0]
    assert sorted(group_ids(root, "q-level-")) == [f"q-level-{n}" for n in range(1, 6)]
    for n, qv in enumerate(levels, start=1):
        xy = uses_xy(group(root, f"q-level-{n}"))
        w = locus_roots([qv])[0]
        np.testing.assert_allclose(xy[:, 0], fx(w.real), atol=TOL_PT)
        np.testing.assert_allclose(xy[:, 1], fy(w.imag), atol=TOL_PT)
    legend = texts(root)
    for qv in ("0", "0.5", "1", "1.5", "2"):
        assert f"q = {qv} psi" in legend
    # The extra mark and the reference roots.
    w = locus_roots([1.2])[0]
    np.testing.assert_allclose(uses_xy(group(root, "q-mark-1")), np.column_stack([fx(w.real), fy(w.imag)]),
                               atol=TOL_PT)
    assert len(uses_xy(group(root, "reference"))) == 3 * Q[::8].size

    # Mode numbers next to the q = 0 points: anchor within 12 pt (5 + 4 pt offset).
    for j in range(3):
        label, xy = text_in(root, f"label-{j + 1}")
        assert label == str(j + 1)
        d = xy - np.array([fx(z[0, j].real), fy(z[0, j].imag)])
        assert 0.0 < d[0] < 12.0 and -12.0 < d[1] < 0.0  # right of and above the point

    # Imaginary axis drawn at Re = 0.
    axis = path_xy(group(root, "imaginary-axis"))
    np.testing.assert_allclose(axis[:, 0], fx(0.0), atol=TOL_PT)
    assert "Re(s), rad/s" in legend and "Im(s), rad/s" in legend and "locus" in legend


def test_root_locus_symbols_interpolate_between_grid_points_and_hz():
    z = locus_roots(Q_COARSE)
    root = svg_root(plots.root_locus_plot(Q_COARSE, z, symbol_every=0.5, hz=True,
                                          branch_labels=["a", None, "c"]))
    w_hz = z / (2 * np.pi)
    page = np.vstack([path_xy(group(root, f"branch-{j + 1}")) for j in range(3)])
    fx, fy = fit_xy(np.column_stack([w_hz.T.ravel().real, w_hz.T.ravel().imag]), page)
    for n, qv in enumerate([0.5, 1.0, 1.5], start=2):  # off-grid: branches are linear in q
        xy = uses_xy(group(root, f"q-level-{n}"))
        w = locus_roots([qv])[0] / (2 * np.pi)
        np.testing.assert_allclose(xy, np.column_stack([fx(w.real), fy(w.imag)]), atol=TOL_PT)
    assert group_ids(root, "label-") == ["label-1", "label-3"]  # None writes no label
    assert "Re(s), Hz" in texts(root)


def test_root_locus_nan_gap_and_many_levels_share_one_marker():
    q = np.linspace(0.0, 10.0, 41)
    z = locus_roots(q)
    z[10:14, 0] = np.nan
    root = svg_root(plots.root_locus_plot(q, z, symbol_every=0.5))
    segs = path_segments(group(root, "branch-1"))
    assert [len(s) for s in segs] == [10, 27]
    assert len(group_ids(root, "q-level-")) == 21  # 0, 0.5, ..., 10
    assert "every Δq = 0.5" in texts(root)


def test_root_locus_png_shows_branch_colours():
    img = png_image(plots.root_locus_plot(Q, locus_roots(Q), fmt="png"))
    for colour in ("#1f77b4", "#ff7f0e", "#2ca02c"):
        assert colour_pixels(img, colour) > 100


# ---------------------------------------------------------------------------
# 2. V-g
# ---------------------------------------------------------------------------
def test_vg_plot_panels_and_crossing(rendered):
    root = svg_root(rendered[("vg", "svg")])
    x, f, g = vg_data()
    assert sorted(group_ids(root, "damping-")) == ["damping-1", "damping-2"]
    assert sorted(group_ids(root, "frequency-")) == ["frequency-1", "frequency-2"]
    page_g = np.vstack([path_xy(group(root, f"damping-{j}")) for j in (1, 2)])
    page_f = np.vstack([path_xy(group(root, f"frequency-{j}")) for j in (1, 2)])
    gx, gy = fit_xy(np.column_stack([np.tile(x, 2), g.T.ravel()]), page_g)
    fx, fy = fit_xy(np.column_stack([np.tile(x, 2), f.T.ravel()]), page_f)
    np.testing.assert_allclose(gx.coef, fx.coef, atol=TOL_PT)  # shared abscissa
    np.testing.assert_allclose(uses_xy(group(root, "crossing-1-damping")), [[gx(1.0), gy(0.0)]], atol=TOL_PT)
    np.testing.assert_allclose(uses_xy(group(root, "crossing-1-frequency")), [[fx(1.0), fy(11.0)]],
                               atol=TOL_PT)
    words = texts(root)
    assert {"q, psi", "frequency, Hz", "damping ratio ζ", "mode 1", "mode 2", "1", "11 Hz"} <= set(words)


# ---------------------------------------------------------------------------
# 3. frequencies vs parameter
# ---------------------------------------------------------------------------
def test_frequencies_plot_log_axis_reference_and_flags():
    p = np.logspace(2, 5, 7)
    f = np.column_stack([np.full(7, 7.0), 2.0 + np.log10(p) ** 2, np.linspace(20, 26, 7)])
    f[3, 2] = np.nan
    flags = np.zeros(f.shape, bool)
    flags[1, 1] = flags[5, 2] = True
    flags[3, 2] = True  # on a NaN: nothing to circle
    p_ref = np.logspace(2, 5, 4)
    root = svg_root(plots.frequencies_vs_parameter_plot(
        p, f, reference=(p_ref, np.column_stack([np.full(4, 7.2), 2.0 + np.log10(p_ref) ** 2])),
        parameter_name="k_θ, lb-in/rad", log_x=True, flagged=flags, mode_labels=["pitch", "bend", None]))
    assert sorted(group_ids(root, "mode-")) == ["mode-1", "mode-2", "mode-3", "mode-label-1", "mode-label-2"]
    assert sorted(group_ids(root, "reference-")) == ["reference-1", "reference-2"]
    page = np.vstack([path_xy(group(root, f"mode-{j}")) for j in (1, 2)])
    fx, fy = fit_xy(np.column_stack([np.tile(np.log10(p), 2), f[:, :2].T.ravel()]), page)
    assert [len(s) for s in path_segments(group(root, "mode-3"))] == [3, 3]
    np.testing.assert_allclose(uses_xy(group(root, "flagged")),
                               [[fx(np.log10(p[1])), fy(f[1, 1])], [fx(np.log10(p[5])), fy(f[5, 2])]], atol=TOL_PT)
    label, xy = text_in(root, "mode-label-2")
    # Vertically centred 8 pt text: its baseline sits within 4 pt of the point.
    assert label == "bend" and abs(xy[1] - fy(f[-1, 1])) < 4.0 and 0.0 < xy[0] - fx(5.0) < 8.0
    words = texts(root)
    assert {"k_θ, lb-in/rad", "frequency, Hz", "model", "direct", "flagged", "100", "1000"} <= set(words)


# ---------------------------------------------------------------------------
# 4. flutter boundary
# ---------------------------------------------------------------------------
def test_flutter_boundary_nan_and_twin_axis():
    p = np.linspace(0.1, 1.0, 10)
    qF = 1.0 + p**2
    qF[[0, 1, 6]] = np.nan
    wF = 10.0 + 5.0 * p
    root = svg_root(plots.flutter_boundary_plot(p, qF, omega_F_hz=wF, parameter_name="k / k0",
                                                reference=(p[::3], qF[::3] * 1.01, wF[::3]), q_label="q_F, psi"))
    segs = path_segments(group(root, "q_F"))
    assert [len(s) for s in segs] == [4, 3]  # split at the NaN gaps
    finite = ~np.isnan(qF)
    fx, fy = fit_xy(np.column_stack([p[finite], qF[finite]]), np.vstack(segs))
    no = uses_xy(group(root, "no-flutter"))
    np.testing.assert_allclose(no[:, 0], fx(p[[0, 1, 6]]), atol=TOL_PT)
    fit_xy(np.column_stack([p, wF]), path_xy(group(root, "omega_F")))  # its own (twin) ordinate
    # Reference points where the reference has a value: p[0] and p[6] are NaN.
    assert len(uses_xy(group(root, "reference-q_F"))) == 2
    assert len(uses_xy(group(root, "reference-omega_F"))) == 4
    words = texts(root)
    assert {"k / k0", "q_F, psi", "flutter frequency ω_F/2π, Hz", "no flutter in range"} <= set(words)


def test_flutter_boundary_marks_points_unstable_at_the_start():
    """Their in-range crossings are not the boundary: off the q_F line, a marker at their abscissa instead."""
    p = np.linspace(0.1, 1.0, 8)
    qF = 1.0 + p**2
    start = p < 0.3
    root = svg_root(plots.flutter_boundary_plot(p, qF, q_D=np.full(8, 3.0), parameter_name="k / k0",
                                                unstable_at_start=start))
    segs = path_segments(group(root, "q_F"))
    assert sum(len(sg) for sg in segs) == int((~start).sum())
    fx, _fy = fit_xy(np.column_stack([p[~start], qF[~start]]), np.vstack(segs))
    marks = uses_xy(group(root, "unstable-at-start"))
    np.testing.assert_allclose(np.sort(marks[:, 0]), np.sort(fx(p[start])), atol=TOL_PT)
    assert "unstable at the range's start" in texts(root)
    assert not root.findall(".//svg:g[@id='no-flutter']", NS)
    with pytest.raises(ValueError, match="unstable_at_start"):
        plots.flutter_boundary_plot(p, qF, parameter_name="p", unstable_at_start=[True])


# ---------------------------------------------------------------------------
# 5. RFA fit
# ---------------------------------------------------------------------------
def test_rfa_fit_argand_tabulated_points_on_curve(rendered):
    root = svg_root(rendered[("rfa", "svg")])
    Qf = gaf(K_FINE)
    for (i, j) in [(0, 0), (1, 2)]:
        tag = f"{i}-{j}"  # 0-based, as the terms requested
        fit = path_xy(group(root, f"fit-{tag}"))
        assert fit.shape == (K_FINE.size, 2)
        fx, fy = fit_xy(np.column_stack([Qf[:, i, j].real, Qf[:, i, j].imag]), fit)
        tab = uses_xy(group(root, f"tab-{tag}"))
        Qt = gaf(K_TAB)[:, i, j]
        np.testing.assert_allclose(tab, np.column_stack([fx(Qt.real), fy(Qt.imag)]), atol=TOL_PT)
    words = texts(root)
    assert {"Q[0,0]", "Q[1,2]", "Re Q", "Im Q", "k=0", "k=1.5", "tabulated", "approximation"} <= set(words)


def test_rfa_fit_callable_equals_array_and_k_style():
    terms = [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1)]
    a = plots.rfa_fit_plot(K_TAB, gaf(K_TAB), gaf, terms, k_fine=K_FINE)
    b = plots.rfa_fit_plot(K_TAB, gaf(K_TAB), gaf(K_FINE), terms, k_fine=K_FINE)
    assert a == b
    root = svg_root(a)
    assert len(group_ids(root, "fit-")) == 5
    assert len(group_ids(root, "axes_")) == 5  # the sixth cell of the 3 x 2 grid is hidden
    root = svg_root(plots.rfa_fit_plot(K_TAB, gaf(K_TAB), gaf(K_TAB), [(1, 1)], style="k"))
    Qt = gaf(K_TAB)[:, 1, 1]
    page = np.vstack([path_xy(group(root, "fit-re-1-1")), path_xy(group(root, "fit-im-1-1"))])
    fx, fy = fit_xy(np.column_stack([np.tile(K_TAB, 2), np.r_[Qt.real, Qt.imag]]), page)
    np.testing.assert_allclose(uses_xy(group(root, "tab-im-1-1")), np.column_stack([fx(K_TAB), fy(Qt.imag)]),
                               atol=TOL_PT)


# ---------------------------------------------------------------------------
# 6. FM error
# ---------------------------------------------------------------------------
def test_fm_error_lines_tolerance_and_integer_ticks(rendered):
    root = svg_root(rendered[("fm_error", "svg")])
    n = np.arange(3, 15)
    e = np.column_stack([30.0 / n**2, -50.0 / n])
    page = np.vstack([path_xy(group(root, f"error-{j}")) for j in (1, 2)])
    fx, fy = fit_xy(np.column_stack([np.tile(n, 2), e.T.ravel()]), page)
    np.testing.assert_allclose(path_xy(group(root, "tolerance-upper"))[:, 1], fy(2.0), atol=TOL_PT)
    np.testing.assert_allclose(path_xy(group(root, "tolerance-lower"))[:, 1], fy(-2.0), atol=TOL_PT)
    ticks = ["".join(g.itertext()).strip() for g in root.iter(f"{{{NS['svg']}}}g")
             if re.fullmatch(r"xtick_\d+", g.get("id") or "")]
    assert ticks and all(re.fullmatch(r"\d+", t) for t in ticks)
    assert {"mode 2", "mode 4", "±2 %", "number of modes", "frequency error, %"} <= set(texts(root))


def test_fm_error_log_axes_plot_magnitudes():
    x = np.logspace(1, 4, 7)
    e = np.array([-8.0, -2.0, 0.0, 0.5, 1.0, 4.0, 16.0])
    root = svg_root(plots.fm_error_plot(x, e, labels=["store pitch"], xlabel="I_f", log_x=True, log_y=True))
    segs = path_segments(group(root, "error-1"))
    assert [len(s) for s in segs] == [2, 4]  # the zero leaves a gap
    nz = e != 0
    fit_xy(np.column_stack([np.log10(x[nz]), np.log10(np.abs(e[nz]))]), np.vstack(segs))
    assert "|frequency error|, %" in texts(root)


# ---------------------------------------------------------------------------
# 7. two-parameter sweep
# ---------------------------------------------------------------------------
def test_sweep_2d_cells_orientation_colours_and_nan():
    p1 = np.linspace(1.0, 2.0, 4)
    p2 = np.array([10.0, 20.0, 40.0])
    Z = p1[:, None] * 10.0 + np.log2(p2 / 10.0)[None, :]  # Z[i, j] at (p1[i], p2[j])
    Z[0, 2] = np.nan
    root = svg_root(plots.sweep_2d_plot(p1, p2, Z, names=("k_1", "k_2"), zlabel="q_F", log_y=True))
    cells = group(root, "heatmap").findall("svg:path", NS)
    assert len(cells) == Z.size
    centres, fills = [], []
    for c in cells:
        xy = np.array([[float(t) for t in pair.split()] for pair in re.findall(r"[ML]([^MLz]+)", c.get("d"))])
        centres.append(0.5 * (xy.min(0) + xy.max(0)))
        fills.append(re.search(r"fill: (#[0-9a-f]{6})", c.get("style")).group(1))
    centres = np.array(centres).reshape(p2.size, p1.size, 2)  # rows of the mesh run along p1
    fx = np.polyfit(p1, centres[0, :, 0], 1)
    fy = np.polyfit(np.log10(p2), centres[:, 0, 1], 1)
    assert fx[0] > 0 and fy[0] < 0
    # Cell centres on the parameter values (geometric midpoints on the log axis).
    np.testing.assert_allclose(np.polyval(fx, p1), centres[0, :, 0], atol=TOL_PT)
    np.testing.assert_allclose(np.polyval(fy, np.log10(p2)), centres[:, 0, 1], atol=TOL_PT)
    zn = (Z - np.nanmin(Z)) / (np.nanmax(Z) - np.nanmin(Z))
    from matplotlib import colormaps

    for j in range(p2.size):
        for i in range(p1.size):
            want = "#d9d9d9" if np.isnan(Z[i, j]) else mcolors.to_hex(colormaps["viridis"](zn[i, j]))
            assert fills[j * p1.size + i] == want
    assert group_ids(root, "contours")
    assert {"k_1", "k_2", "q_F", "no value"} <= set(texts(root))


# ---------------------------------------------------------------------------
# 8. Bode
# ---------------------------------------------------------------------------
def test_bode_first_order_and_unwrapped_delay_phase():
    w = np.logspace(-1, 2, 61)
    tau = 0.2  # phase reaches -20 rad: wraps six times if not unwrapped
    H = np.column_stack([1.0 / (1.0 + 1j * w), np.exp(-1j * w * tau)])
    root = svg_root(plots.bode_plot(w, H, labels=["lag", "delay"]))
    mag = np.c_[-10.0 * np.log10(1.0 + w**2), np.zeros_like(w)]
    phase = np.c_[-np.degrees(np.arctan(w)), -np.degrees(w * tau)]
    page_m = np.vstack([path_xy(group(root, f"magnitude-{j}")) for j in (1, 2)])
    page_p = np.vstack([path_xy(group(root, f"phase-{j}")) for j in (1, 2)])
    fit_xy(np.column_stack([np.tile(np.log10(w), 2), mag.T.ravel()]), page_m)
    fit_xy(np.column_stack([np.tile(np.log10(w), 2), phase.T.ravel()]), page_p)
    assert {"magnitude, dB", "phase, deg", "ω, rad/s", "lag", "delay"} <= set(texts(root))


# ---------------------------------------------------------------------------
# 9. time histories
# ---------------------------------------------------------------------------
def test_time_history_panels_share_time_and_title_is_drawn(rendered):
    root = svg_root(rendered[("time", "svg")])
    t = T_HIST
    fx0, _ = fit_xy(np.column_stack([t, np.sin(2.0 * t)]), path_xy(group(root, "series-0-0")))
    page = np.vstack([path_xy(group(root, f"series-1-{i}")) for i in (0, 1)])
    fx1, _ = fit_xy(np.column_stack([np.tile(t, 2), np.r_[t, 0.5 - t**2]]), page)
    np.testing.assert_allclose(fx1.coef, fx0.coef, atol=1e-6)  # one time axis for both panels
    assert {"response", "sensors", "deflections", "y1", "delta1", "delta2", "time t, s"} <= set(texts(root))


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------
def _rl(**kw):
    args = dict(q=Q, roots=locus_roots(Q))
    args.update(kw)
    return plots.root_locus_plot(args.pop("q"), args.pop("roots"), **args)


def _fr(**kw):
    args = dict(p=np.arange(1.0, 5.0), freq_hz=np.ones((4, 2)), parameter_name="p")
    args.update(kw)
    return plots.frequencies_vs_parameter_plot(args.pop("p"), args.pop("freq_hz"), **args)


BAD = [
    ("q", lambda: _rl(q=Q[::-1])),
    ("q", lambda: _rl(q=np.r_[Q[:-1], np.inf])),
    ("roots", lambda: _rl(roots=locus_roots(Q)[:-1])),
    ("roots", lambda: _rl(roots=np.full((Q.size, 2), np.nan + 0j))),
    ("roots", lambda: _rl(roots=np.tile(np.where(Q > 1, complex(np.inf, 1.0), 1j)[:, None], (1, 2)))),
    ("branch_labels", lambda: _rl(branch_labels=["1", "2"])),
    ("symbol_every", lambda: _rl(symbol_every=-0.5)),
    ("symbol_every", lambda: _rl(symbol_every=1e-5)),
    ("q_marks", lambda: _rl(q_marks=[2.5])),
    ("reference", lambda: _rl(reference=(Q,))),
    (r"reference\[1\]", lambda: _rl(reference=(Q[:3], np.ones(4)))),
    ("fmt", lambda: _rl(fmt="jpeg")),
    ("figsize", lambda: _rl(figsize=(100, 3))),
    ("dpi", lambda: _rl(dpi=0)),
    ("dpi", lambda: _rl(figsize=(40, 40), dpi=1200)),
    ("damping", lambda: plots.vg_plot(np.arange(3.0), np.ones((3, 2)), np.ones((3, 3)))),
    ("freq_hz", lambda: plots.vg_plot(np.arange(3.0), np.ones((2, 2)), np.ones((2, 2)))),
    (r"crossings\[0\]", lambda: plots.vg_plot(np.arange(3.0), np.ones(3), np.ones(3), crossings=[(1.0,)])),
    ("p", lambda: _fr(p=np.arange(4.0), log_x=True)),
    ("freq_hz", lambda: _fr(freq_hz=np.ones((4, 2)) * 1j)),
    ("flagged", lambda: _fr(flagged=np.ones((4, 2)))),
    ("flagged", lambda: _fr(flagged=np.ones((4, 3), bool))),
    ("parameter_name", lambda: _fr(parameter_name=None)),
    ("q_F", lambda: plots.flutter_boundary_plot(np.arange(3.0), np.ones(4), parameter_name="p")),
    ("omega_F_hz", lambda: plots.flutter_boundary_plot(np.arange(3.0), np.ones(3), omega_F_hz=np.ones(2),
                                                       parameter_name="p")),
    ("q_F", lambda: plots.flutter_boundary_plot(np.arange(3.0), [1.0, np.inf, 2.0], parameter_name="p")),
    ("Q_tab", lambda: plots.rfa_fit_plot(K_TAB, gaf(K_TAB)[:-1], gaf, [(0, 0)])),
    ("Q_fit", lambda: plots.rfa_fit_plot(K_TAB, gaf(K_TAB), gaf(K_FINE), [(0, 0)])),
    ("Q_fit", lambda: plots.rfa_fit_plot(K_TAB, gaf(K_TAB), lambda k: gaf(k)[:, :1], [(0, 0)])),
    (r"terms\[1\]", lambda: plots.rfa_fit_plot(K_TAB, gaf(K_TAB), gaf, [(0, 0), (2, 0)])),
    ("terms", lambda: plots.rfa_fit_plot(K_TAB, gaf(K_TAB), gaf, [])),
    ("k", lambda: plots.rfa_fit_plot(K_TAB - 1.0, gaf(K_TAB), gaf, [(0, 0)])),
    ("style", lambda: plots.rfa_fit_plot(K_TAB, gaf(K_TAB), gaf, [(0, 0)], style="nyquist")),
    ("labels", lambda: plots.fm_error_plot(np.arange(3.0), np.ones((3, 2)), labels=["a"], xlabel="n")),
    ("error_percent", lambda: plots.fm_error_plot(np.arange(3.0), np.ones(4), labels=["a"], xlabel="n")),
    ("tolerance", lambda: plots.fm_error_plot(np.arange(3.0), np.ones(3), labels=["a"], xlabel="n",
                                              tolerance=0)),
    ("Z", lambda: plots.sweep_2d_plot(np.arange(3.0), np.arange(2.0), np.ones((2, 3)), names=("a", "b"),
                                      zlabel="z")),
    ("Z", lambda: plots.sweep_2d_plot(np.arange(3.0), np.arange(2.0), np.full((3, 2), np.nan),
                                      names=("a", "b"), zlabel="z")),
    ("p2", lambda: plots.sweep_2d_plot(np.arange(3.0), np.arange(1.0), np.ones((3, 1)), names=("a", "b"),
                                       zlabel="z")),
    ("names", lambda: plots.sweep_2d_plot(np.arange(3.0), np.arange(2.0), np.ones((3, 2)), names="ab",
                                          zlabel="z")),
    ("omega", lambda: plots.bode_plot(np.arange(3.0), np.ones(3))),
    ("H", lambda: plots.bode_plot(np.arange(1.0, 4.0), np.ones(4))),
    ("labels", lambda: plots.bode_plot(np.arange(1.0, 4.0), np.ones((3, 2)), labels=["a"])),
    ("fig", lambda: plots.render("not a figure", "png")),
    ("t", lambda: plots.time_history_plot(T_HIST[::-1], [T_HIST], labels=[["y"]], ylabels=["y"])),
    (r"series\[1\]", lambda: plots.time_history_plot(T_HIST, [T_HIST, T_HIST[:-1]], labels=[["y"], ["z"]],
                                                      ylabels=["y", "z"])),
    ("title", lambda: plots.time_history_plot(T_HIST, [T_HIST], labels=[["y"]], ylabels=["y"], title=3)),
]


@pytest.mark.parametrize("name, call", BAD, ids=[f"{i}-{n}" for i, (n, _) in enumerate(BAD)])
def test_bad_inputs_raise_value_error_naming_the_argument(name, call):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        call()


def test_dollar_signs_are_not_mathtext_and_rcparams_are_restored():
    import matplotlib as mpl

    before = (mpl.rcParams["svg.hashsalt"], mpl.rcParams["svg.fonttype"])
    q = np.linspace(0.0, 1.0, 5)
    root = svg_root(plots.root_locus_plot(q, 1j * (1 + q), branch_labels=["$x^2$"], title="cost $5 and $6"))
    assert {"$x^2$", "cost $5 and $6"} <= set(texts(root))
    assert (mpl.rcParams["svg.hashsalt"], mpl.rcParams["svg.fonttype"]) == before


# ---------------------------------------------------------------------------
# threads
# ---------------------------------------------------------------------------
def test_concurrent_rendering_matches_serial(rendered):
    jobs = [(name, fmt) for name in sorted(CASES) for fmt in plots.FORMATS] * 2
    with ThreadPoolExecutor(max_workers=6) as pool:
        out = list(pool.map(lambda job: CASES[job[0]](job[1]), jobs))
    for job, data in zip(jobs, out):
        assert data == rendered[job], job
