"""Closed-loop aeroservoelastic queries through the service (typical section with a flap).

The Theodorsen typical section (a = -1/5, x_theta = 0.1, mu = 20, r^2 = 6/25,
omega_h/omega_theta = 2/5; b = rho = omega_theta = 1) is uploaded as a modal
basis in (h, alpha) with its flap column and control mass coupling, a
third-order actuator and the pitch-rate law delta_c = g alpha'.  The
reference is the frequency-domain determinant with exact Theodorsen
functions (tests/validation/test_closed_loop_section.py).
"""

from __future__ import annotations

import copy
import io
import json

import numpy as np
import pytest
import scipy.linalg as sla

from app.numerics.theodorsen import typical_section_flap_gaf, typical_section_model
from tests.helpers import is_problem
from tests.validation import test_closed_loop_section as ref
from worker.loop import run_once

FLIGHT = {"condition": "matched", "density": 1.0, "V_range": [0.5, 4.0]}


def _npz(**a) -> bytes:  # noqa: ANN003
    buf = io.BytesIO()
    np.savez(buf, **a)
    return buf.getvalue()


@pytest.fixture
def section_model(client, ctx):  # noqa: ANN001, ANN201
    M, K = typical_section_model(ref.A_EA, 0.1, 20.0, 0.24, 0.4)
    M_cb = M[0, 0] * np.array([[0.005], [0.001 + (ref.C_HINGE - ref.A_EA) * 0.005]])
    basis = {"omega_f": np.sqrt(sla.eigh(K, M, eigvals_only=True)), "GM_f": M, "GK_f": K, "phi_f": np.eye(2),
             "Mf": np.zeros((2, 2)), "labels": np.array([[1, 3], [1, 5]]), "M_cf": M_cb}
    mb = client.post("/v1/modal-bases", files={"file": ("section.npz", _npz(**basis))})
    assert mb.status_code == 201, mb.text
    k = np.linspace(0.0, 2.0, 41)
    Q = typical_section_flap_gaf(k, ref.A_EA, ref.C_HINGE)[:, :2, :]
    aero = client.post("/v1/aero", files={"file": ("q.npz", _npz(Q=Q, k=k))},
                       data={"mach": "0", "semichord": "1", "convention": "eq14", "basis": "modal", "n_control": "1"})
    assert aero.status_code == 201, aero.text
    den = np.polymul([1.0, ref.P_ACT], [1.0, 2 * ref.ZETA_ACT * ref.WA_ACT, ref.WA_ACT**2]).tolist()
    defn = {
        "modal_basis_id": mb.json()["id"], "n_modes": 2, "damping": 0.0,
        "aero": {"dataset_id": aero.json()["id"], "rfa": {"lag_roots": [-0.05, -0.15, -0.4, -1.0, -2.0]}},
        "control": {
            "surfaces": [None],
            "actuators": [{"num": [ref.P_ACT * ref.WA_ACT**2], "den": den}],
            "sensors": [{"name": "alpha_dot", "sites": [{"grid": 1, "component": 5}], "kind": "velocity"}],
            "law": {"gain": [[1.0]]},
        },
    }
    r = client.post("/v1/models", json=defn)
    assert r.status_code == 202, r.text
    assert run_once(ctx) == "succeeded"
    return defn, r.json()["id"]


def test_closed_loop_flutter_against_the_exact_determinant(client, section_model):  # noqa: ANN001
    _defn, mid = section_model
    url = f"/v1/models/{mid}/flutter"
    open_ = client.post(url, json={"flight": FLIGHT}).json()["flutter"]
    zero = client.post(url, json={"flight": FLIGHT, "loop": "closed", "law": {"gain": [[0.0]]}}).json()["flutter"]
    # Zero gains: the closed loop is the open loop (to the crossing tolerance).
    assert zero["dynamic_pressure"] == pytest.approx(open_["dynamic_pressure"], rel=1e-6)
    assert zero["frequency_hz"] == pytest.approx(open_["frequency_hz"], rel=1e-6)
    sec = {"M": typical_section_model(ref.A_EA, 0.1, 20.0, 0.24, 0.4)[0],
           "K": typical_section_model(ref.A_EA, 0.1, 20.0, 0.24, 0.4)[1]}
    sec["M_cb"] = sec["M"][0, 0] * np.array([[0.005], [0.001 + (ref.C_HINGE - ref.A_EA) * 0.005]])
    x0 = ref._direct(sec, 0.0, np.array([ref.U_F_PUBLISHED, ref.W_F_PUBLISHED]))
    prev = open_["velocity"]
    for g in (1.0, 2.0):
        closed = client.post(url, json={"flight": FLIGHT, "loop": "closed", "law": {"gain": [[g]]}}).json()["flutter"]
        x0 = ref._direct(sec, g, x0)
        # Acceptance: 0.5 % in U_F against the exact frequency-domain solution with the same law.
        assert closed["velocity"] == pytest.approx(x0[0], rel=5e-3)
        assert closed["velocity"] > prev, "pitch-rate feedback must raise the flutter speed"
        prev = closed["velocity"]
    model_law = client.post(url, json={"flight": FLIGHT, "loop": "closed"}).json()
    assert model_law["loop"] == "closed" and model_law["flutter"]["velocity"] > open_["velocity"]


def test_frequency_and_time_responses(client, section_model):  # noqa: ANN001
    _defn, mid = section_model
    fr = client.post(f"/v1/models/{mid}/frequency-response",
                     json={"dynamic_pressure": 2.0, "velocity": 2.0, "omega_range": [0.05, 20.0], "n_points": 300,
                           "law": {"gain": [[-1.0]]}})
    assert fr.status_code == 200, fr.text
    out = fr.json()
    assert np.array(out["magnitude_db"]).shape == (300, 1, 1) and out["outputs"] == ["alpha_dot"]
    gm = out["margins"]["gain_margin_db"]
    # Scaling the destabilizing law by its gain margin must put a closed-loop root on the axis.
    g_neutral = -(10 ** (gm / 20))
    A = np.array(client.post(f"/v1/models/{mid}/state-space", json={
        "dynamic_pressure": 2.0, "velocity": 2.0, "loop": "closed", "law": {"gain": [[g_neutral]]}}).json()["A"])
    lam = np.linalg.eigvals(A)
    w_pc = out["margins"]["phase_crossover_rad_s"]
    assert np.min(np.abs(lam - 1j * w_pc)) < 1e-3 * w_pc
    svg = client.post(f"/v1/models/{mid}/frequency-response",
                      json={"dynamic_pressure": 1.5, "velocity": np.sqrt(3.0), "format": "svg"})
    assert svg.status_code == 200 and svg.headers["content-type"].startswith("image/svg+xml")
    tr = client.post(f"/v1/models/{mid}/time-response",
                     json={"dynamic_pressure": 1.0, "velocity": np.sqrt(2.0), "t_end": 20.0, "n_steps": 2000,
                           "loop": "open", "input": {"type": "step", "amplitude": 0.01}})
    assert tr.status_code == 200, tr.text
    t = tr.json()
    d = np.array(t["deflections"])
    # A stable actuator with unit DC gain settles on the commanded deflection.
    assert d[-1, 0] == pytest.approx(0.01, rel=1e-3)
    png = client.post(f"/v1/models/{mid}/time-response", json={"dynamic_pressure": 1.0, "velocity": 1.4, "format": "png"})
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
    ss = client.post(f"/v1/models/{mid}/state-space", json={"dynamic_pressure": 1.0, "velocity": 1.4, "loop": "closed"})
    A = np.array(ss.json()["A"])
    assert A.shape == (2 * 2 + 5 + 3, 2 * 2 + 5 + 3)
    is_problem(client.post(f"/v1/models/{mid}/time-response", json={"dynamic_pressure": 1.0, "velocity": 1.4,
                                                                     "input": {"type": "gust", "duration": 1.0}}),
               422, "input.type")


def test_gain_schedule_by_variation_value(client, ctx, section_model):  # noqa: ANN001
    """A law scheduled on a variation parameter equals the explicit law at the interpolated gain."""
    defn, _ = section_model
    d = copy.deepcopy(defn)
    d["name"] = "scheduled"
    # An extra pitch spring to ground at the alpha DOF (nominal 0: the uploaded section).
    d["variations"] = [{"name": "k_alpha", "kind": "spring", "sites": [{"grid": 1, "component": 5}], "nominal": 0.0}]
    d["control"]["law"] = {"schedule": {"parameter": "k_alpha", "values": [0.0, 0.01], "gains": [[[0.0]], [[2.0]]]}}
    r = client.post("/v1/models", json=d)
    assert r.status_code == 202, r.text
    assert run_once(ctx) == "succeeded"
    mid = r.json()["id"]
    url = f"/v1/models/{mid}/flutter"
    for k_alpha, g in ((0.005, 1.0), (0.0025, 0.5), (0.02, 2.0)):
        sched = client.post(url, json={"flight": FLIGHT, "loop": "closed", "variation": {"k_alpha": k_alpha}}).json()
        explicit = client.post(url, json={"flight": FLIGHT, "loop": "closed", "variation": {"k_alpha": k_alpha},
                                          "law": {"gain": [[g]]}}).json()
        assert sched["flutter"]["velocity"] == pytest.approx(explicit["flutter"]["velocity"], rel=1e-9)
    # A closed-loop sweep (one batched search, the scheduled law and the mass coupling per
    # point) gives each point's single closed-loop answer.
    grid = [0.0025, 0.005, 0.0075, 0.02]
    sw = client.post(f"/v1/models/{mid}/sweeps", json={"parameters": {"k_alpha": grid}, "frequencies": False,
                                                       "flutter": {"flight": FLIGHT, "loop": "closed"}})
    assert sw.status_code == 200, sw.text
    for k_alpha, q_F in zip(grid, sw.json()["flutter_dynamic_pressure"]):
        one = client.post(url, json={"flight": FLIGHT, "loop": "closed", "variation": {"k_alpha": k_alpha}}).json()
        assert q_F == pytest.approx(one["flutter"]["dynamic_pressure"], rel=1e-5)
    bad = copy.deepcopy(d)
    bad["name"] = "bad schedule"
    bad["control"]["law"]["schedule"]["parameter"] = "nope"
    is_problem(client.post("/v1/models", json=bad), 422, "control.law.schedule.parameter")
    bad["control"]["law"]["schedule"] = {"parameter": "k_alpha", "values": [0.01, 0.0], "gains": [[[0.0]], [[1.0]]]}
    is_problem(client.post("/v1/models", json=bad), 422, "values")


def test_bad_control_definitions(client, section_model):  # noqa: ANN001
    defn, _ = section_model

    def bad(mutate, field):  # noqa: ANN001
        d = copy.deepcopy(defn)
        d["name"] = "variant"
        mutate(d["control"])
        is_problem(client.post("/v1/models", json=d), 422, field)

    bad(lambda c: c["actuators"][0].update(den=[1.0, -2.0, 1.0]), "control.actuators[0]")
    bad(lambda c: c["actuators"][0].update(num=[1.0, 0.0, 0.0, 0.0, 1.0]), "control.actuators[0]")
    bad(lambda c: c["sensors"][0]["sites"][0].update(grid=7), "control.sensors[0].sites[0]")
    bad(lambda c: c["law"].update(gain=[[1.0, 2.0]]), "control.law")
    bad(lambda c: c.update(surfaces=[None, None], actuators=c["actuators"] * 2), "control.surfaces")
    is_problem(client.post(f"/v1/models/{section_model[1]}/flutter",
                           json={"flight": FLIGHT, "loop": "closed", "method": "pk"}), 422, "method")
    assert json.dumps(defn)  # the fixture definition itself stays valid


def test_closed_loop_divergence_is_named_on_its_structural_branch(client, section_model):  # noqa: ANN001
    """The pitch-rate law has no static gain, so the closed loop diverges where the open loop does
    (U_D = sqrt(mu r^2 / (1 + 2a)) = 2.83 b omega_theta); the real root through s = 0 is named on the
    structural branch the open-loop answer gives, not on the lag, actuator or compensator root it
    was tracked from."""
    _defn, mid = section_model
    url = f"/v1/models/{mid}/flutter"
    open_ = client.post(url, json={"flight": FLIGHT}).json()["divergence"]
    closed = client.post(url, json={"flight": FLIGHT, "loop": "closed"}).json()["divergence"]
    assert open_["velocity"] == pytest.approx(np.sqrt(20.0 * 0.24 / (1 + 2 * ref.A_EA)), rel=5e-2)
    assert closed["dynamic_pressure"] == pytest.approx(open_["dynamic_pressure"], rel=1e-5)
    assert open_["branch"]["kind"] == "structural"
    assert closed["branch"] == open_["branch"]
    # Without the estimates (whose closed-loop eigenvectors name it otherwise) the null vector of
    # the closed-loop matrix at q_D names the same branch.
    bare = client.post(url, json={"flight": FLIGHT, "loop": "closed", "estimates": False}).json()["divergence"]
    assert "error_estimate" not in bare
    assert bare["branch"] == open_["branch"]


def test_a_closed_loop_unstable_from_the_start_of_the_range_says_so(client, section_model):  # noqa: ANN001
    """Strong positive pitch-rate feedback (gain -100) destabilizes the loop at the lowest speed already: the answer
    has no destabilizing crossing at all in the range, so without ``unstable_at_start`` it would read as stable.
    Reference: the closed-loop state-space matrix at the range's low end, whose roots with Re > 0 (upper members)
    are the listed ones."""
    _defn, mid = section_model
    law = {"gain": [[-100.0]]}
    r = client.post(f"/v1/models/{mid}/flutter", json={"flight": FLIGHT, "loop": "closed", "law": law})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["flutter"] is None and body["divergence"] is None
    start = body["unstable_at_start"]
    q_lo, V_lo = 0.5 * FLIGHT["density"] * FLIGHT["V_range"][0] ** 2, FLIGHT["V_range"][0]
    assert start and all(s["dynamic_pressure"] == pytest.approx(q_lo) for s in start)
    A = np.array(client.post(f"/v1/models/{mid}/state-space", json={
        "dynamic_pressure": q_lo, "velocity": V_lo, "loop": "closed", "law": law}).json()["A"])
    w = np.linalg.eigvals(A)
    ref = np.sort_complex(w[(w.real > 1e-9 * np.abs(w).max()) & (w.imag >= 0)])
    got = np.sort_complex(np.array([complex(*s["eigenvalue"]) for s in start]))
    np.testing.assert_allclose(got, ref, rtol=1e-8)
    assert any(w.startswith("the case is unstable at the low end") for w in body["warnings"]), body["warnings"]
    assert "an actuator root" in body["warnings"][0]
