"""Flutter answers carry an error estimate and parameter sensitivities; both checked independently.

* The estimate against the direct reference: p-k on the lowest 16 modes of
  the actual FE structure with the tabulated GAFs projected on them (no
  fictitious masses, no rational approximation).
* The sensitivities against central finite differences of the service's
  own answers.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.api.test_aero_stability import aero_model  # noqa: F401  (fixture)
from tests.helpers import direct_pk

FLIGHT = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}


def _flutter(client, mid, **body):  # noqa: ANN001, ANN003, ANN202
    r = client.post(f"/v1/models/{mid}/flutter", json={"flight": FLIGHT} | body)
    assert r.status_code == 200, r.text
    return r.json()


def test_flutter_error_estimate_against_direct_solutions(client, aero_model):  # noqa: ANN001, F811
    wing, _defn, mid = aero_model
    checked = 0
    for ratio in (0.03, 0.1, 1.0, 21.0):
        kt = ratio * wing.k_theta
        out = _flutter(client, mid, variation={"k_theta": kt})
        for c in out["crossings"]:
            e = c["error_estimate"]
            assert e["q_relative"] is not None and e["q_relative"] >= 0
            assert e["flagged"] == (e["q_relative"] > 0.01) and e["threshold"] == 0.01
        f = out["flutter"]
        ref = direct_pk(wing, kt)[0].flutter
        actual = f["dynamic_pressure"] / ref.q - 1
        est = f["error_estimate"]["q_relative"]
        if abs(actual) > 5e-4:
            checked += 1
            assert abs(actual) / 3 <= est <= 3 * abs(actual), (ratio, actual, f["error_estimate"])
            # The signed parts are (q - q_true) / q_true: their sum has the sign of the actual error.
            signed = f["error_estimate"]["structural"] + f["error_estimate"]["aerodynamic"]
            assert signed * actual > 0, (ratio, actual, f["error_estimate"])
    assert checked >= 2  # measured: 0.72 % and 0.44 % at 3 % and 10 % of the nominal spring
    # A tighter threshold flags the same answer; estimates can be switched off.
    tight = _flutter(client, mid, variation={"k_theta": 0.03 * wing.k_theta}, error_threshold=1e-4)
    assert tight["flutter"]["error_estimate"]["flagged"] is True
    warn = [w for w in tight["warnings"] if w.startswith("flutter: estimated error of q")]
    assert len(warn) == 1
    e = tight["flutter"]["error_estimate"]
    assert f"likely {'low' if e['structural'] + e['aerodynamic'] < 0 else 'high'} by about" in warn[0]
    assert not any(w.startswith("flutter:") for w in _flutter(client, mid, variation={"k_theta": kt})["warnings"])
    plain = _flutter(client, mid, estimates=False)
    assert "error_estimate" not in plain["flutter"] and "sensitivities" not in plain["flutter"]


NONMATCHED = {"condition": "nonmatched", "velocity": 80.0, "q_range": [100.0, 7000.0]}


@pytest.mark.parametrize("method, flight", [("state_space", FLIGHT), ("pk", FLIGHT), ("state_space", NONMATCHED)])
def test_flutter_sensitivities_match_central_differences(client, aero_model, method, flight):  # noqa: ANN001, F811
    wing, _defn, mid = aero_model
    kt = 0.1 * wing.k_theta
    h = 1e-3 * kt
    kw = {"method": method, "q_rtol": 1e-10, "flight": flight}
    base = _flutter(client, mid, variation={"k_theta": kt}, **kw)
    plus = _flutter(client, mid, variation={"k_theta": kt + h}, estimates=False, **kw)
    minus = _flutter(client, mid, variation={"k_theta": kt - h}, estimates=False, **kw)
    for kind in ("flutter", "divergence"):
        c, cp, cm = base[kind], plus[kind], minus[kind]
        assert c is not None and cp is not None and cm is not None, kind
        s = c["sensitivities"]
        fd_q = (cp["dynamic_pressure"] - cm["dynamic_pressure"]) / (2 * h)
        assert s["dq_dp"]["k_theta"] == pytest.approx(fd_q, rel=0.01), (kind, s, fd_q)
        if kind == "flutter":
            fd_w = (cp["omega_rad_s"] - cm["omega_rad_s"]) / (2 * h)
            assert s["domega_dp"]["k_theta"] == pytest.approx(fd_w, rel=0.01), (s, fd_w)
            assert abs(fd_q) * kt > 1e-3 * c["dynamic_pressure"]  # a sensitivity worth checking
        else:
            assert s["domega_dp"]["k_theta"] == 0.0


def test_frequency_sensitivities_match_central_differences(client, aero_model):  # noqa: ANN001, F811
    wing, _defn, mid = aero_model
    kt = 0.3 * wing.k_theta
    h = 1e-4 * kt
    r = client.post(f"/v1/models/{mid}/frequencies",
                    json={"batch": {"k_theta": [kt, kt + h, kt - h]}, "n_modes": 8, "sensitivities": True})
    assert r.status_code == 200, r.text
    out = r.json()
    w = np.asarray(out["omega_rad_s"])
    d = np.asarray(out["domega_dp"], dtype=float)
    assert d.shape == (3, 8, 1)
    fd = (w[1] - w[2]) / (2 * h)
    # The spring moves the store-pitch modes; the others barely (|dw/dp| kt < 1e-6 w: round-off there).
    big = np.abs(fd) * kt > 1e-3 * w[0]
    assert big.sum() >= 2
    np.testing.assert_allclose(d[0, big, 0], fd[big], rtol=0.01)
    assert "domega_dp" not in client.post(f"/v1/models/{mid}/frequencies", json={"variation": {}}).json()


def test_flutter_validation_job_reproduces_the_direct_reference(client, ctx, aero_model):  # noqa: ANN001, F811
    from worker.loop import run_once

    wing, _defn, mid = aero_model
    kt = 0.03 * wing.k_theta
    body = {"variation": {"k_theta": kt}, "n_modes": 5, "flutter": {"flight": FLIGHT, "n_modes_direct": 16}}
    r = client.post(f"/v1/models/{mid}/validations", json=body)
    assert r.status_code == 202, r.text
    assert run_once(ctx) == "succeeded"
    res = client.get(f"/v1/jobs/{r.json()['id']}").json()["result"]["flutter"]
    # The job's direct reference is the independent direct p-k of the same case (same modes, same table).
    ref = direct_pk(wing, kt, V_range=(1.0, 110.0))[0]
    assert res["n_modes_direct"] == 16
    assert res["flutter"]["direct"]["dynamic_pressure"] == pytest.approx(ref.flutter.q, rel=1e-5)
    assert res["flutter"]["direct"]["omega_rad_s"] == pytest.approx(ref.flutter.omega, rel=1e-5)
    assert res["divergence"]["direct"]["dynamic_pressure"] == pytest.approx(ref.divergence.q, rel=1e-5)
    # The service's side is the flutter endpoint's answer, with its estimate beside the actual error.
    own = _flutter(client, mid, variation={"k_theta": kt})["flutter"]
    f = res["flutter"]
    assert f["service"]["dynamic_pressure"] == pytest.approx(own["dynamic_pressure"], rel=1e-9)
    assert f["q_error"] == pytest.approx(own["dynamic_pressure"] / ref.flutter.q - 1, rel=1e-4)
    assert f["omega_error"] == pytest.approx(own["omega_rad_s"] / ref.flutter.omega - 1, rel=1e-4)
    assert f["q_error_estimate"] == own["error_estimate"]["q_relative"]
    assert abs(f["q_error"]) / 3 <= f["q_error_estimate"] <= 3 * abs(f["q_error"])


def test_flutter_validation_refuses_what_has_no_direct_reference(client, ctx):  # noqa: ANN001
    from tests.helpers import is_problem, wing_model_definition, wing_structure
    from worker.loop import run_once

    wing, st = wing_structure(client)
    mid = client.post("/v1/models", json=wing_model_definition(st["id"], wing)).json()["id"]
    assert run_once(ctx) == "succeeded"
    r = client.post(f"/v1/models/{mid}/validations", json={"flutter": {"flight": FLIGHT}})
    is_problem(r, 422, "flutter")
    assert "aerodynamics" in r.json()["detail"]
