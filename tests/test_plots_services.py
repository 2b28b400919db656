"""The plots the API serves, checked on their figure objects against the JSON answers of the same
service: units from the uploads on every axis, divergence beside flutter, the root-locus mode window,
V in matched flight, log axes for log grids, natural frequencies with flutter.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.plots.figure import capture
from app.schemas.stability import FlutterQuery, RootLocusQuery, SweepQuery
from app.services import stability as stab
from tests.test_pages import _build
from worker.loop import run_once


@pytest.fixture
def aero_model(client, ctx):  # noqa: ANN001, ANN201
    """(tenant id, model id, the pages' default flight) of the bundled wing with aerodynamics."""
    from app.services import pages
    from app.services.queries import load_reduced
    from app.services.tenants import authenticate

    _wing, _defn, mid = _build(client, ctx, aero=True)
    assert run_once(ctx) == "succeeded"
    tid = authenticate(ctx, client.headers["X-API-Key"]).tenant_id
    return tid, mid, pages._default_flight(load_reduced(ctx, tid, mid))


def _gids(fig, prefix: str) -> list[str]:  # noqa: ANN001
    return sorted({a.get_gid() for a in fig.findobj() if (a.get_gid() or "").startswith(prefix)})


def _by_gid(fig, gid: str):  # noqa: ANN001, ANN202
    found = [a for a in fig.findobj() if a.get_gid() == gid]
    assert len(found) == 1, (gid, len(found))
    return found[0]


def _legend(fig) -> list[str]:  # noqa: ANN001
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    return [t.get_text() for lg in legends for t in lg.get_texts()]


def _plot(call):  # noqa: ANN001, ANN202
    with capture() as figs:
        call()
    assert len(figs) == 1
    return figs[0]


def test_root_locus_mode_window_hides_fictitious_and_lag_branches_by_default(client, ctx, aero_model):  # noqa: ANN001
    tid, mid, flight = aero_model
    js = client.post(f"/v1/models/{mid}/root-locus", json={"flight": flight, "include_lags": True}).json()
    modes = [b["mode"] for b in js["branches"] if b["kind"] == "structural"]
    assert any(b["kind"] == "lag" for b in js["branches"])
    summary = client.get(f"/v1/models/{mid}").json()["summary"]
    fict = [i + 1 for i in summary["fictitious_modes"]]  # at the basic case the branch modes are the basic modes
    assert fict and set(fict) <= set(modes)

    body = dict(flight=flight, format="svg", include_lags=False)
    fig = _plot(lambda: stab.root_locus(ctx, tid, mid, RootLocusQuery(**body)))
    texts = [a.get_text() for a in fig.axes[0].texts if (a.get_gid() or "").startswith("label-")]
    labels = sorted(int(t) for t in texts if t.isdigit())
    assert labels == sorted(set(modes) - set(fict))             # fictitious-mass and lag branches hidden
    # A divergence on a root that is no mode's upper member is drawn too, named after its mode.
    assert all(t.endswith(" (divergence)") and int(t.split()[0]) in labels for t in texts if not t.isdigit())
    f_max = max(summary["basic_frequencies_hz"][m - 1] for m in labels) * 2 * np.pi
    # The view covers the drawn modes, not the fictitious-mass one above them.
    assert f_max < fig.axes[0].get_ylim()[1] < summary["basic_frequencies_hz"][fict[0] - 1] * 2 * np.pi

    fig = _plot(lambda: stab.root_locus(ctx, tid, mid, RootLocusQuery(**body, modes=[1, 2], omega_max=120.0)))
    ax = fig.axes[0]
    # Modes 1 and 2, and the real root through s = 0 of mode 1's divergence (a lag root here).
    assert _gids(fig, "branch-") == ["branch-1", "branch-2", "branch-3"]
    assert sorted(a.get_text() for a in ax.texts if (a.get_gid() or "").startswith("label-")) == [
        "1", "1 (divergence)", "2"]
    assert ax.get_ylim()[1] <= 120.0
    every = _plot(lambda: stab.root_locus(ctx, tid, mid, RootLocusQuery(**body, include_fictitious=True)))
    assert len(_gids(every, "branch-")) == len(modes) + 1  # every mode and the divergence's real root
    # Title, units on the q legend and on the axes (the aero upload declares Pa; lengths m, time s).
    assert fig._suptitle.get_text().startswith("Root locus (Eq. 14), V = ")
    assert " Pa" in fig._suptitle.get_text() and "m/s" in fig._suptitle.get_text()
    assert ax.get_xlabel() == "Re(s), rad/s"
    r = client.post(f"/v1/models/{mid}/root-locus", json={**body, "modes": [0]})
    assert r.status_code == 422 and "modes" in r.text
    r = client.post(f"/v1/models/{mid}/root-locus", json={**body, "plot": "vg", "x_axis": "V"})
    assert r.status_code == 422 and r.json()["field"] == "x_axis"      # V is fixed in nonmatched flight
    r = client.post(f"/v1/models/{mid}/root-locus", json={**body, "modes": [99]})
    assert r.status_code == 422 and r.json()["field"] == "modes"


def test_root_locus_and_vg_mark_the_services_divergence(ctx, aero_model):  # noqa: ANN001
    tid, mid, flight = aero_model
    fl = stab.flutter(ctx, tid, mid, FlutterQuery(variation={"k_theta": 100.0}, flight=flight))
    d = fl["divergence"]
    assert fl["flutter"] is None and d is not None and d["branch"]["kind"] == "structural"
    body = dict(variation={"k_theta": 100.0}, flight=flight, format="svg", symbol_every=2000.0)
    fig = _plot(lambda: stab.root_locus(ctx, tid, mid, RootLocusQuery(**body)))
    mark = _by_gid(fig, "divergence-1")
    assert (mark.get_xdata()[0], mark.get_ydata()[0]) == (0.0, 0.0)
    assert f"divergence q_D = {d['dynamic_pressure']:.4g} Pa (mode {d['branch']['mode']})" in _legend(fig)
    assert "q = 2000 Pa" in _legend(fig)

    vg = _plot(lambda: stab.root_locus(ctx, tid, mid, RootLocusQuery(**body, plot="vg")))
    assert vg.axes[1].get_xlabel() == "q, Pa"                        # nonmatched: fixed V, q varies
    assert _by_gid(vg, "divergence-1-damping").get_xdata()[0] == d["dynamic_pressure"]
    assert "divergence" in _legend(vg)


def test_vg_in_matched_flight_is_drawn_against_V_and_offers_nastran_g(ctx, aero_model):  # noqa: ANN001
    tid, mid, _flight = aero_model
    flight = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}
    fl = stab.flutter(ctx, tid, mid, FlutterQuery(variation={"k_theta": 20.0}, flight=flight))
    assert fl["flutter"] is not None and fl["divergence"] is not None
    body = dict(variation={"k_theta": 20.0}, flight=flight, format="svg", plot="vg")
    fig = _plot(lambda: stab.root_locus(ctx, tid, mid, RootLocusQuery(**body)))
    ax_z, ax_f = fig.axes[:2]
    assert ax_f.get_xlabel() == "V, m/s" and ax_z.get_ylabel() == "damping ratio ζ = −Re(s)/|s|"
    assert _by_gid(fig, "crossing-1-damping").get_xdata()[0] == fl["flutter"]["velocity"]
    assert _by_gid(fig, "crossing-1-frequency").get_ydata()[0] == fl["flutter"]["frequency_hz"]
    assert _by_gid(fig, "divergence-1-damping").get_xdata()[0] == fl["divergence"]["velocity"]
    assert {"flutter", "divergence"} <= set(_legend(fig))

    g = _plot(lambda: stab.root_locus(ctx, tid, mid, RootLocusQuery(**body, damping_measure="g")))
    assert g.axes[0].get_ylabel().startswith("g = 2 Re(s)/|Im(s)|")
    # g = 2 Re/|Im| ~ -2 zeta for the light damping of the flutter branch below V_F.
    curves = lambda fig: np.concatenate([ln.get_ydata() for ln in fig.axes[0].lines  # noqa: E731
                                         if (ln.get_gid() or "").startswith("damping-") and ln.get_gid()[8:].isdigit()])
    zeta, gg = curves(fig), curves(g)
    light = np.isfinite(zeta) & (np.abs(zeta) < 0.05)
    assert light.sum() > 5
    np.testing.assert_allclose(gg[light], -2.0 * zeta[light] / np.sqrt(1 - zeta[light] ** 2), rtol=1e-9)


def test_sweep_plots_log_grids_units_divergence_and_frequencies_with_flutter(ctx, aero_model):  # noqa: ANN001
    tid, mid, flight = aero_model
    ks = np.geomspace(20.0, 200.0, 5).tolist()
    fq = FlutterQuery(flight=flight)
    res = stab.sweep(ctx, tid, mid, SweepQuery(parameters={"k_theta": ks}, flutter=fq, frequencies=True, n_modes=4))
    assert res["units"]["dynamic_pressure"] == "Pa" and res["units"]["parameters"]["k_theta"] == "N*m/rad"
    fig = _plot(lambda: stab.sweep_plot(res, "svg"))
    ax_q, ax_f = fig.axes[:2]
    assert ax_q.get_xscale() == "log"                                   # a factor 10 in geometric steps
    assert ax_q.get_ylabel() == "dynamic pressure q_F, q_D, Pa" and ax_f.get_xlabel() == "k_theta, N*m/rad"
    qd = np.array([np.nan if v is None else v for v in res["divergence_dynamic_pressure"]], float)
    np.testing.assert_array_equal(_by_gid(fig, "q_D").get_ydata(), qd)
    assert np.isfinite(qd).any()
    assert _gids(fig, "natural-") == [f"natural-{j}" for j in range(1, 5)]   # frequencies AND flutter drawn
    np.testing.assert_allclose(_by_gid(fig, "natural-1").get_ydata(), np.asarray(res["frequency_hz"])[:, 0])
    only = stab.sweep(ctx, tid, mid, SweepQuery(parameters={"k_theta": ks}, flutter=fq, frequencies=False))
    assert stab.sweep_plot(only, "png") != stab.sweep_plot(res, "png")

    lin = stab.sweep(ctx, tid, mid, SweepQuery(parameters={"k_theta": np.linspace(20.0, 60.0, 5).tolist()}))
    assert _plot(lambda: stab.sweep_plot(lin, "svg")).axes[0].get_xscale() == "linear"


def test_rfa_plot_titles_the_requested_0_based_term(client, aero_model):  # noqa: ANN001
    _tid, mid, _flight = aero_model
    svg = client.get(f"/v1/models/{mid}/rfa/plot", params={"terms": "0,0;1,2"}).text
    assert "Q[0,0]" in svg and "Q[1,2]" in svg and "Q[1,1]" not in svg


def test_root_locus_and_vg_show_the_flight_range_asked(client, ctx, aero_model):  # noqa: ANN001
    """Matched flight from V = 30 m/s: the branches are tracked (and named) from a tiny q, but the JSON
    locus and the V-g plot start at the range's low end and stay within it.  The first point's roots
    are eigenvalues of the Eq. 14 matrix the state-space route returns at q(30 m/s), 30 m/s (to 1e-9
    of the largest), and the V-g curves are the JSON branches' damping ratios."""
    tid, mid, _flight = aero_model
    flight = {"condition": "matched", "density": 1.225, "V_range": [30.0, 110.0]}
    js = client.post(f"/v1/models/{mid}/root-locus", json={"flight": flight}).json()
    V = np.asarray(js["velocity"])
    assert V[0] == pytest.approx(30.0, rel=1e-12) and V[-1] == pytest.approx(110.0, rel=1e-12)
    assert np.all(np.diff(V) > 0)
    q0 = js["dynamic_pressure"][0]
    A = np.asarray(client.post(f"/v1/models/{mid}/state-space",
                               json={"dynamic_pressure": q0, "velocity": 30.0}).json()["A"])
    want = np.linalg.eigvals(A)
    got = np.array([complex(b["re"][0], b["im"][0]) for b in js["branches"]])
    assert got.size >= 10
    assert np.abs(got[:, None] - want[None, :]).min(axis=1).max() <= 1e-9 * np.abs(want).max()
    fig = _plot(lambda: stab.root_locus(ctx, tid, mid, RootLocusQuery(flight=flight, format="svg", plot="vg")))
    line = [ln for ln in fig.axes[0].lines if ln.get_gid() == "damping-1"][0]
    np.testing.assert_allclose(line.get_xdata(), V)
    mode1 = [b for b in js["branches"] if b["kind"] == "structural" and b["mode"] == 1 and b["member"] == "upper"][0]
    np.testing.assert_allclose(np.asarray(line.get_ydata(), float), np.asarray(mode1["damping_ratio"], float),
                               equal_nan=True)
