"""A case already unstable at the low end of the flight range: every stability answer says so.

The example wing's store pitch spring ``k_theta`` joins two DOFs only, so the actual
stiffness is indefinite exactly when ``k_theta < 0``: the frequency query then reports a
mode of negative stiffness (a real root ``s = 2 pi |f|`` at rest), which is the reference
for the flutter answer's root at the range's low end.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.cli.stability import render_flutter
from app.client.results import FlutterResult, Sweep
from tests.api.test_aero_stability import aero_model  # noqa: F401  (fixture)
from tests.reliability.test_sweep_fanout import _drain

FLIGHT = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}
Q_LO = 0.5 * 1.225 * 1.0**2


def test_a_negative_spring_is_unstable_from_the_start_of_the_range(client, aero_model):  # noqa: ANN001, F811
    _wing, _defn, mid = aero_model
    freq = client.post(f"/v1/models/{mid}/frequencies", json={"variation": {"k_theta": -5.0}}).json()
    assert freq["unstable"][0][0] and freq["frequency_hz"][0][0] < 0
    s_rest = 2 * np.pi * abs(freq["frequency_hz"][0][0])
    for method in ("state_space", "pk"):
        r = client.post(f"/v1/models/{mid}/flutter", json={"variation": {"k_theta": -5.0}, "flight": FLIGHT,
                                                          "method": method})
        assert r.status_code == 200, r.text
        body = r.json()
        (root,) = body["unstable_at_start"]
        assert root["type"] == "divergence" and root["branch"] == {**root["branch"], "kind": "structural", "mode": 1}
        assert root["dynamic_pressure"] == pytest.approx(Q_LO, rel=1e-12)
        # q_lo = 0.61 Pa moves the root of the structure at rest by parts in 1e4 (tolerance 1e-3).
        assert root["eigenvalue"][0] == pytest.approx(s_rest, rel=1e-3) and root["eigenvalue"][1] == 0.0
        assert root["damping_ratio"] == pytest.approx(-1.0)
        # The branch starts where the frequency answer puts that mode: at -sqrt|lambda| / 2 pi.
        assert root["branch"]["frequency_hz_at_q0"] == pytest.approx(freq["frequency_hz"][0][0], rel=1e-9)
        assert all(c["branch"]["frequency_hz_at_q0"] == pytest.approx(freq["frequency_hz"][0][0], rel=1e-9)
                   for c in body["crossings"] if c["branch"]["mode"] == 1)
        assert any("unstable at the low end of the flight range" in w for w in body["warnings"]), body["warnings"]
        parsed = FlutterResult.from_json(body)
        assert parsed.unstable_at_start == body["unstable_at_start"]
        assert "UNSTABLE at the start of the range" in render_flutter(parsed)
    nominal = client.post(f"/v1/models/{mid}/flutter", json={"flight": FLIGHT}).json()
    assert nominal["unstable_at_start"] == [] and nominal["flutter"] is not None
    assert not any("unstable at the low end" in w for w in nominal["warnings"] or [])
    text = render_flutter(FlutterResult.from_json(nominal))
    assert "UNSTABLE" not in text
    # The crossings table says of each crossing whether it is valid (inside the table's k range).
    rows = text.split("crossings\n", 1)[1].splitlines()[2:2 + len(nominal["crossings"])]
    assert [r.split()[-1] for r in rows] == ["yes" if c["valid"] else "no" for c in nominal["crossings"]]


def test_a_range_starting_above_the_divergence_reports_it(client, aero_model):  # noqa: ANN001, F811
    """Fixed V = 80 m/s: divergence at q_D ~ 4042 Pa (the full range's answer); a range from 5000 Pa is unstable
    at its start on the diverged mode, although its first crossing is a flutter one."""
    _wing, _defn, mid = aero_model
    full = client.post(f"/v1/models/{mid}/flutter", json={
        "flight": {"condition": "nonmatched", "velocity": 80.0, "q_range": [0.0, 8000.0]}}).json()
    q_D = full["divergence"]["dynamic_pressure"]
    assert full["unstable_at_start"] == [] and q_D < 5000.0
    assert not any(c["dynamic_pressure"] < 5000.0 and c["direction"] == "stabilizing" for c in full["crossings"])
    roots = {}
    for method in ("state_space", "pk"):
        part = client.post(f"/v1/models/{mid}/flutter", json={
            "method": method, "flight": {"condition": "nonmatched", "velocity": 80.0, "q_range": [5000.0, 8000.0]}})
        assert part.status_code == 200, part.text
        body = part.json()
        assert body["divergence"] is None
        div = [r for r in body["unstable_at_start"] if r["type"] == "divergence"]
        assert len(div) == 1 and div[0]["dynamic_pressure"] == 5000.0 and div[0]["eigenvalue"][0] > 0
        assert div[0]["branch"]["kind"] == "structural"
        assert div[0]["branch"]["mode"] == full["divergence"]["branch"]["mode"]
        assert any("unstable at the low end" in w for w in body["warnings"])
        roots[method] = div[0]["eigenvalue"][0]
    # p-k's real root (quasi-steady aerodynamics of the table near k = 0, damping included) against the
    # state-space root at q_lo, whose lag states carry the unsteady part: 15 %.  Without the
    # aerodynamic damping, p-k's root was 7.8 times the state-space one.
    assert roots["pk"] == pytest.approx(roots["state_space"], rel=0.15)


def test_both_methods_list_the_same_unstable_roots_past_the_divergence_of_a_negative_spring(client, aero_model):  # noqa: ANN001, F811
    """k_theta = -5 at V = 80 m/s from q = 5000 Pa: two real roots (the negative spring's mode and the diverged
    one) and one oscillatory root, by the state-space matrix's eigenvalues.  p-k lists the same kinds: a p-k
    branch that has turned real is no oscillation (its k = 0 iterate once came out as a 'flutter' root of
    0 Hz), its real roots come from the table's aerodynamics near k = 0 and are named after the branch p-k
    tracked to a real root (by their shape alone they looked like mode 2 at this q)."""
    _wing, _defn, mid = aero_model
    flight = {"condition": "nonmatched", "velocity": 80.0, "q_range": [5000.0, 8000.0]}
    kinds = {}
    for method in ("state_space", "pk"):
        body = client.post(f"/v1/models/{mid}/flutter", json={"method": method, "flight": flight,
                                                               "variation": {"k_theta": -5.0}}).json()
        roots = body["unstable_at_start"]
        kinds[method] = sorted((r["type"], r["branch"]["mode"]) for r in roots)
        for r in roots:
            assert r["eigenvalue"][0] > 0
            if r["type"] == "flutter":
                assert r["frequency_hz"] > 1.0 and r["eigenvalue"][1] > 0
            else:
                assert r["eigenvalue"][1] == 0.0 and r["frequency_hz"] == 0.0
    # Named alike: the real roots on the negative spring's mode, the oscillation on mode 2.
    assert kinds["state_space"] == kinds["pk"] == [("divergence", 1), ("divergence", 1), ("flutter", 2)]


def test_sweeps_and_monte_carlo_count_the_cases_unstable_at_the_start(client, ctx, aero_model):  # noqa: ANN001, F811
    wing, _defn, mid = aero_model
    sw = client.post(f"/v1/models/{mid}/sweeps", json={"parameters": {"k_theta": [-5.0, 470.0]},
                                                       "flutter": {"flight": FLIGHT}})
    assert sw.status_code == 200, sw.text
    assert sw.json()["unstable_at_start"] == [True, False]
    np.testing.assert_array_equal(Sweep.from_json(sw.json()).unstable_at_start, [True, False])
    svg = client.post(f"/v1/models/{mid}/sweeps", json={"parameters": {"k_theta": [-5.0, 100.0, 470.0]},
                                                        "flutter": {"flight": FLIGHT}, "format": "svg"})
    assert svg.status_code == 200 and 'id="unstable-at-start"' in svg.text
    assert any(w.startswith("1 of 2 points are unstable") for w in sw.json()["warnings"]), sw.json()["warnings"]

    q_limit = 3000.0
    mc = client.post(f"/v1/models/{mid}/monte-carlo", json={
        "distributions": {"k_theta": {"kind": "normal", "mean": 0.5 * wing.k_theta, "std": 0.6 * wing.k_theta}},
        "n_samples": 128, "sampling": "random", "seed": 5, "q_limit": q_limit, "flutter": {"flight": FLIGHT}})
    assert mc.status_code == 202, mc.text
    _drain(ctx)
    out = client.get(f"/v1/jobs/{mc.json()['id']}").json()
    assert out["status"] == "succeeded", out
    res = out["result"]
    rows = client.get(f"/v1/jobs/{mc.json()['id']}/download", params={"format": "csv"}).text.strip().splitlines()
    assert rows[0].split(",")[-1] == "unstable_at_start"
    k = np.array([float(r.split(",")[0]) for r in rows[1:]])
    start = np.array([r.split(",")[-1] == "true" for r in rows[1:]])
    np.testing.assert_array_equal(start, k < 0)  # indefinite stiffness exactly when k_theta < 0
    assert 0 < res["n_unstable_at_start"] == int(np.sum(k < 0))
    assert res["instability_dynamic_pressure"]["p1"] == pytest.approx(Q_LO)
    q_F = np.array([float(r.split(",")[1]) if r.split(",")[1] else np.inf for r in rows[1:]])
    q_D = np.array([float(r.split(",")[4]) if r.split(",")[4] else np.inf for r in rows[1:]])
    failed = start | (np.fmin(q_F, q_D) < q_limit)
    assert res["probability_below_q_limit"]["probability"] == pytest.approx(failed.mean(), abs=1e-12)
    assert any("samples are unstable at the low end" in w for w in res["warnings"]), res["warnings"]



def test_a_validation_job_compares_the_instability_at_the_start(client, ctx, aero_model):  # noqa: ANN001, F811
    """Nominal spring: the job's direct reference (p-k on the actual structure's full-order modes) and the service
    agree that nothing is unstable at the start.  A negative spring makes the actual K indefinite (the FM solve's
    negative eigenvalue bounds the full-order one from above), which the direct eigensolver cannot take: refused
    at the request, naming the variation, instead of a job that fails."""
    from tests.helpers import is_problem
    from worker.loop import run_once

    _wing, _defn, mid = aero_model
    r = client.post(f"/v1/models/{mid}/validations", json={"variation": {"k_theta": 470.0}, "n_modes": 5,
                                                           "flutter": {"flight": FLIGHT}})
    assert r.status_code == 202, r.text
    assert run_once(ctx) == "succeeded"
    job = client.get(f"/v1/jobs/{r.json()['id']}").json()
    assert job["status"] == "succeeded", job
    assert job["result"]["flutter"]["unstable_at_start"] == {"service": [], "direct": []}
    bad = client.post(f"/v1/models/{mid}/validations", json={"variation": {"k_theta": -5.0}, "n_modes": 5,
                                                             "flutter": {"flight": FLIGHT}})
    is_problem(bad, 422, "variation")
    assert "negative stiffness" in bad.json()["detail"] and "[1]" in bad.json()["detail"]
