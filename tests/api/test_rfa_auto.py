"""The automatic RFA over HTTP: the default without settings, its certificate, modes_at, table metadata.

The acceptance reference is independent of the service: the exact
frequency-domain flutter of the actual structure on its own full-order modes
with the strip theory evaluated exactly at every k
(:func:`app.examples.wing_aero.direct_flutter`, no fictitious masses, no
rational approximation, no interpolation).
"""

from __future__ import annotations

import copy
import io

import numpy as np
import pytest

from app.examples.bundled import example_aero, example_definition
from app.examples.wing_aero import direct_flutter, flight_condition
from tests.helpers import is_problem, wing_structure
from worker.loop import run_once

#: Spring range of the store case, as fractions of nominal (the issue's 0.03-20x).
RANGE = (0.03, 20.0)


def _npz(Q, k, **extra) -> bytes:  # noqa: ANN001, ANN003
    buf = io.BytesIO()
    np.savez(buf, Q=Q, k=k, **extra)
    return buf.getvalue()


def _upload(client, wing, *, form=True, file_meta=None):  # noqa: ANN001, ANN202
    ex = example_aero(wing)
    data = {"convention": "eq14", "basis": "physical"}
    if form:
        data.update(mach="0.0", semichord=str(ex["semichord"]))
    files = {"file": ("gaf.npz", _npz(ex["Q"], ex["k"], **(file_meta or {})))}
    return client.post("/v1/aero", files=files, data=data)


def _auto_definition(st_id, wing, aero_id, **rfa):  # noqa: ANN001, ANN003, ANN202
    defn = example_definition(st_id, wing, aero_id)
    if rfa:
        defn["aero"]["rfa"] = rfa
    else:
        del defn["aero"]["rfa"]  # no RFA settings at all
    defn["variations"][0]["range"] = [RANGE[0] * wing.k_theta, RANGE[1] * wing.k_theta]
    return defn


def _build(client, ctx, defn):  # noqa: ANN001, ANN202
    m = client.post("/v1/models", json=defn)
    assert m.status_code == 202, m.text
    assert run_once(ctx) == "succeeded"
    body = client.get(f"/v1/models/{m.json()['id']}").json()
    assert body["status"] == "ready", body
    return body


def _matched_flutter(client, mid, k_theta):  # noqa: ANN001, ANN202
    fc = flight_condition()
    r = client.post(f"/v1/models/{mid}/flutter", json={
        "variation": {"k_theta": k_theta},
        "flight": {"condition": "matched", "density": fc.rho, "V_range": list(fc.V_range), "n_points": 41},
    })
    assert r.status_code == 200, r.text
    return r.json()


@pytest.fixture
def wing_aero(client):  # noqa: ANN001, ANN201
    wing, st = wing_structure(client)
    r = _upload(client, wing)
    assert r.status_code == 201, r.text
    return wing, st["id"], r.json()["id"]


def test_no_rfa_settings_builds_certified_auto_fit_matching_direct_flutter(client, ctx, wing_aero):  # noqa: ANN001
    wing, st_id, aero_id = wing_aero
    body = _build(client, ctx, _auto_definition(st_id, wing, aero_id))
    assert body["definition"]["aero"]["rfa"]["method"] == "auto"
    aero = body["summary"]["aero"]
    cert = aero["certificate"]
    # Basic case plus both ends of the declared range, on each design flight.
    labels = {d["label"] for d in cert["design_points"]}
    assert labels == {"basic", "k_theta lo", "k_theta hi"}
    assert cert["passed"] is True and "warning" not in aero
    assert cert["design_flight_source"] == "derived"
    for d in cert["design_points"]:
        assert d["passed"] is True
        if d["pk"] is not None:
            assert abs(d["q_difference"]) <= cert["tolerance"] and abs(d["omega_difference"]) <= cert["tolerance"]
            assert d["n_lags"] == cert["n_lags"] and d["k_f"] == cert["k_f"]
    assert cert["method"] in ("minimum_state", "roger") and aero["method"] == cert["method"]
    assert aero["requested_method"] == "auto" and aero["weighting"] == "physical_design_points"
    # The relative fit error is a fraction of |Q| at each k, not a ratio of tiny terms.
    assert 0 <= aero["fit_relative_error_max"] < 0.05
    # Modes at the soft end of the spring range by default.
    assert body["summary"]["modes_at"]["k_theta"] == pytest.approx(RANGE[0] * wing.k_theta)

    mid = body["id"]
    # Tolerance against the direct full-order, exact-aerodynamics flutter: 1 % in q_F, 0.5 % in omega_F.
    # Measured: q_F +0.04 % to +0.07 %, omega_F <= +0.05 % (Roger fallback, 6 lags).
    for r in (0.03, 0.035, 1.0, 20.0):
        ans = _matched_flutter(client, mid, r * wing.k_theta)
        assert ans["warnings"] == []
        f, d = ans["flutter"], direct_flutter(wing, r * wing.k_theta)
        assert f is not None, f"no flutter at ratio {r}"
        assert f["dynamic_pressure"] == pytest.approx(d.q, rel=0.01), f"k_theta ratio {r}"
        assert f["omega_rad_s"] == pytest.approx(d.omega, rel=0.005), f"k_theta ratio {r}"


def test_high_aspect_ratio_wing_without_rfa_settings(client, ctx):  # noqa: ANN001
    # Twice the span, torsion (2.3 Hz) close to the first bending mode (1.4 Hz): bending-torsion
    # flutter at k = 0.16-0.17, 12-13 m/s.  No RFA settings; spring range 0.03-20x nominal.
    import json

    from app.examples.wing import make_wing_store
    from app.examples.wing_aero import default_k_table, reference_semichord, wing_gaf
    from tests.helpers import upload_structure

    wing = make_wing_store(semispan=2.4, GJ=12.0, EI=700.0)
    labels = json.dumps([list(map(int, x)) for x in wing.dof_labels])
    st = upload_structure(client, wing.K, wing.M, labels=labels, name="high-aspect wing")
    assert st.status_code in (200, 201), st.text
    k = default_k_table()
    files = {"file": ("gaf.npz", _npz(wing_gaf(wing, k), k, semichord=reference_semichord(wing), mach=0.0))}
    ae = client.post("/v1/aero", files=files, data={"convention": "eq14", "basis": "physical"})
    assert ae.status_code == 201, ae.text
    body = _build(client, ctx, _auto_definition(st.json()["id"], wing, ae.json()["id"]))
    cert = body["summary"]["aero"]["certificate"]
    assert cert["passed"] is True, cert["choice"]
    fc = flight_condition()
    V_max = 40.0
    for r in (0.03, 1.0, 20.0):
        ans = client.post(f"/v1/models/{body['id']}/flutter", json={
            "variation": {"k_theta": r * wing.k_theta},
            "flight": {"condition": "matched", "density": fc.rho, "V_range": [0.0, V_max], "n_points": 41},
        })
        assert ans.status_code == 200, ans.text
        f = ans.json()["flutter"]
        d = direct_flutter(wing, r * wing.k_theta, q_range=(0.0, 0.5 * fc.rho * V_max**2))
        assert f is not None and d.flutter is not None
        # Measured: q_F -0.42 % to -0.50 %, omega_F +0.07 % (Roger fallback, 8 lags).  The certificate
        # covers the derived design flights (flutter k 0.04-0.09), not this matched one (k 0.16).
        assert f["dynamic_pressure"] == pytest.approx(d.q, rel=0.01), f"k_theta ratio {r}"
        assert f["omega_rad_s"] == pytest.approx(d.omega, rel=0.005), f"k_theta ratio {r}"


def test_certificate_says_when_the_tolerance_is_out_of_reach(client, ctx, wing_aero):  # noqa: ANN001
    # 1e-7 relative agreement between an RFA and p-k is not reachable with 4 Minimum-State lags
    # or a one-root Roger fit: the model still becomes ready, says so, and every answer warns.
    wing, st_id, aero_id = wing_aero
    body = _build(client, ctx, _auto_definition(st_id, wing, aero_id, method="auto", tolerance=1e-7, max_lags=4,
                                                max_roger_lags=1))
    aero = body["summary"]["aero"]
    cert = aero["certificate"]
    assert cert["passed"] is False
    assert cert["fallback"] == "roger"
    assert [t["method"] for t in cert["tried"]] == ["minimum_state", "roger"]
    assert any(not d["passed"] for d in cert["design_points"])
    assert "misses" in cert["choice"] and "tolerance" in aero["warning"]
    ans = _matched_flutter(client, body["id"], wing.k_theta)
    assert ans["warnings"] and "certificate" in ans["warnings"][0]


def test_auto_refuses_hand_settings_and_roger_uses_k_f(client, ctx, wing_aero):  # noqa: ANN001
    wing, st_id, aero_id = wing_aero
    bad = _auto_definition(st_id, wing, aero_id, method="auto", n_lags=6)
    is_problem(client.post("/v1/models", json=bad), 422, "n_lags")
    bad = _auto_definition(st_id, wing, aero_id)
    bad["variations"][0]["range"] = [10.0, 5.0]
    is_problem(client.post("/v1/models", json=bad), 422, "range")
    bad = _auto_definition(st_id, wing, aero_id)
    extra = {"kind": "mass", "sites": [{"dof": 3}], "nominal": 0.0, "range": [0.0, 1.0]}
    bad["variations"] += [{**extra, "name": f"m{i}"} for i in range(4)]  # 1 + 2 x 5 design points > 9
    is_problem(client.post("/v1/models", json=bad), 422, "variations")
    bad = _auto_definition(st_id, wing, aero_id)
    bad["modes_at"] = {"nope": 1.0}
    is_problem(client.post("/v1/models", json=bad), 422, "modes_at")

    # Roger with a k_f: the fit is exact there (before, k_f was stored and ignored).
    defn = example_definition(st_id, wing, aero_id)
    defn["aero"]["rfa"] = {"method": "roger", "lag_roots": [-0.02, -0.1, -0.5], "k_f": 0.5}
    body = _build(client, ctx, defn)
    z = np.load(io.BytesIO(client.get(f"/v1/models/{body['id']}/rfa", params={"format": "npz"}).content))
    assert str(z["constraints"]) == "k0_kf"
    k, Q = z["tab_k"], z["tab_Q"]
    i = int(np.argmin(np.abs(k - 0.5)))
    s = 1j * k[i]
    lag = s / (s - z["R"])
    Qt = z["A0"] + z["A1"] * s + z["A2"] * s * s + (z["D"] * lag[None, :]) @ z["E"]
    assert np.abs(Qt - Q[i]).max() <= 1e-9 * np.abs(Q[i]).max()


def test_modes_at_the_soft_end_of_a_spring_range(client, ctx, wing_aero):  # noqa: ANN001
    # A small fictitious inertia (0.2x the store's) leaves the basis sensitive to where the modes
    # are computed: at the stiff nominal the soft cases are off by up to 0.7 %, with modes at the
    # soft end of the declared range (the default rule) by 0.05 % (numbers over 25 values in
    # 0.03-20x; the reference is the direct full-order modes of each actual structure).
    wing, st_id, _aero_id = wing_aero
    base = example_definition(st_id, wing)
    base["fictitious_masses"][0]["value"] = 0.2 * float(wing.properties["store_inertia"])
    nominal = _build(client, ctx, base)
    ranged = copy.deepcopy(base)
    ranged["variations"][0]["range"] = [RANGE[0] * wing.k_theta, RANGE[1] * wing.k_theta]
    soft = _build(client, ctx, ranged)
    assert nominal["summary"]["modes_at"]["k_theta"] == pytest.approx(wing.k_theta)
    assert soft["summary"]["modes_at"]["k_theta"] == pytest.approx(RANGE[0] * wing.k_theta)
    explicit = copy.deepcopy(base)
    explicit["modes_at"] = {"k_theta": RANGE[0] * wing.k_theta}
    assert _build(client, ctx, explicit)["summary"]["fictitious_frequencies_hz"] == pytest.approx(
        soft["summary"]["fictitious_frequencies_hz"], rel=1e-9)
    # Same basic case either way.
    assert np.allclose(nominal["summary"]["basic_frequencies_hz"][:6], soft["summary"]["basic_frequencies_hz"][:6],
                       rtol=5e-3)
    from app.numerics.fm import direct_modes

    ratios = (0.03, 0.1, 0.3, 3.0, 20.0)
    refs = np.array([direct_modes(wing.stiffness(r * wing.k_theta), wing.M, 7).omega_f for r in ratios]) / (2 * np.pi)
    errs = []
    for b in (nominal, soft):
        r = client.post(f"/v1/models/{b['id']}/frequencies",
                        json={"batch": {"k_theta": [r * wing.k_theta for r in ratios]}, "n_modes": 7})
        assert r.status_code == 200, r.text
        errs.append(float(np.abs(np.array(r.json()["frequency_hz"]) / refs - 1).max()))
    assert errs[1] < errs[0] / 3 and errs[1] < 1e-3, errs


def test_table_metadata_from_the_npz(client, ctx):  # noqa: ANN001
    wing, _st = wing_structure(client)
    b = float(example_aero(wing)["semichord"])
    r = _upload(client, wing, form=False, file_meta={"semichord": b, "mach": 0.3})
    assert r.status_code == 201, r.text
    assert r.json()["semichord"] == pytest.approx(b) and r.json()["mach"] == pytest.approx(0.3)
    is_problem(_upload(client, wing, file_meta={"semichord": 2 * b}), 422, "semichord")
    is_problem(_upload(client, wing, file_meta={"mach": 0.7}), 422, "mach")
    is_problem(_upload(client, wing, form=False), 422, "semichord")
    # Agreeing values are accepted.
    assert _upload(client, wing, file_meta={"semichord": b, "mach": 0.0}).status_code in (200, 201)
