"""Compute limits of queries and jobs: estimated before any work, refused with 413 naming the limit.

The estimates count the dense kernels' textbook operations on the case's state count ``N``.
The reference for ``N`` is independent of the estimate: the size of the matrix that
``/state-space`` returns for the same case (Eq. 14 alone, or with the loop).
"""

from __future__ import annotations

import numpy as np
import pytest

from app.cli.stability import render_flutter
from app.client.results import FlutterResult
from app.services.query_costs import EIG_FLOPS, FREQUENCY_FLOPS, LU_FLOPS, PK_STEPS, SWEEP_EIGS
from tests.api.test_aero_stability import aero_model  # noqa: F401  (fixture)
from tests.api.test_closed_loop import section_model  # noqa: F401  (fixture)
from tests.helpers import is_problem

FLIGHT = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}


def _states(client, mid: str, loop: str = "none") -> int:  # noqa: ANN001
    r = client.post(f"/v1/models/{mid}/state-space", json={"dynamic_pressure": 1.0, "velocity": 1.0, "loop": loop})
    assert r.status_code == 200, r.text
    return len(r.json()["A"])


def _refused(r, limit_name: str, field: str, estimate: float) -> None:  # noqa: ANN001
    is_problem(r, 413, field)
    body = r.json()
    assert body["limit_name"] == limit_name and limit_name in body["detail"]
    assert body["estimate_flops"] == pytest.approx(estimate, rel=1e-12) and body["estimate_flops"] > body["limit"]


def test_a_flutter_search_beyond_the_limit_is_refused_and_one_within_it_refines_less(client, ctx, aero_model,  # noqa: ANN001, F811
                                                                                    monkeypatch):
    _wing, _defn, mid = aero_model
    N = _states(client, mid)
    eig = EIG_FLOPS * N**3
    full = client.post(f"/v1/models/{mid}/flutter", json={"flight": FLIGHT}).json()
    locus = client.post(f"/v1/models/{mid}/root-locus", json={"flight": FLIGHT}).json()
    # The initial grid (13 points and the reference point) alone over the limit: nothing is computed.
    monkeypatch.setattr(ctx.settings, "max_query_flops", 13.5 * eig)
    _refused(client.post(f"/v1/models/{mid}/flutter", json={"flight": FLIGHT}), "FICTUS_MAX_QUERY_FLOPS",
             "flight.n_points", 14 * eig)
    for fmt in ("json", "svg"):
        _refused(client.post(f"/v1/models/{mid}/root-locus", json={"flight": FLIGHT, "format": fmt}),
                 "FICTUS_MAX_QUERY_FLOPS", "flight.n_points", 26 * eig if fmt == "json" else 14 * eig)
    # Room for the initial grid and a little refinement: the answer comes, from a capped grid, and the
    # crossings are those of the unlimited search (to its q_rtol, 1e-6) where the cap does not bind.
    monkeypatch.setattr(ctx.settings, "max_query_flops", 41.0 * eig)
    capped = client.post(f"/v1/models/{mid}/root-locus", json={"flight": FLIGHT})
    assert capped.status_code == 200, capped.text
    assert len(capped.json()["dynamic_pressure"]) <= 40 < len(locus["dynamic_pressure"])
    monkeypatch.setattr(ctx.settings, "max_query_flops", 200.0 * eig)
    again = client.post(f"/v1/models/{mid}/flutter", json={"flight": FLIGHT}).json()
    assert again["flutter"]["dynamic_pressure"] == pytest.approx(full["flutter"]["dynamic_pressure"], rel=2e-6)
    assert again["divergence"]["dynamic_pressure"] == pytest.approx(full["divergence"]["dynamic_pressure"], rel=2e-6)


def test_pk_sweeps_frequencies_and_jobs_are_bounded(client, ctx, aero_model, monkeypatch):  # noqa: ANN001, F811
    wing, _defn, mid = aero_model
    n = len(client.post(f"/v1/models/{mid}/frequencies", json={}).json()["frequency_hz"][0])
    N = _states(client, mid)
    pk = 2.0 * 61 * n * PK_STEPS * 4.0 * LU_FLOPS * (2 * n + 2) ** 3
    monkeypatch.setattr(ctx.settings, "max_query_flops", 0.9 * pk)
    _refused(client.post(f"/v1/models/{mid}/flutter", json={"flight": FLIGHT, "method": "pk"}),
             "FICTUS_MAX_QUERY_FLOPS", "flight.n_points", pk)
    grid = (wing.k_theta * np.geomspace(0.1, 10.0, 50)).tolist()
    sweep = 50 * (FREQUENCY_FLOPS * n**3 + SWEEP_EIGS * EIG_FLOPS * N**3)
    monkeypatch.setattr(ctx.settings, "max_query_flops", 0.9 * sweep)
    _refused(client.post(f"/v1/models/{mid}/sweeps", json={"parameters": {"k_theta": grid}, "flutter": {"flight": FLIGHT}}),
             "FICTUS_MAX_QUERY_FLOPS", "parameters", sweep)
    # A flight's own grid scales the sweep's estimate: 120 points instead of the default 12.
    fine = {**FLIGHT, "n_points": 120}
    sweep_fine = 50 * (FREQUENCY_FLOPS * n**3 + 10 * SWEEP_EIGS * EIG_FLOPS * N**3)
    monkeypatch.setattr(ctx.settings, "max_query_flops", 0.9 * sweep_fine)
    _refused(client.post(f"/v1/models/{mid}/sweeps", json={"parameters": {"k_theta": grid}, "flutter": {"flight": fine}}),
             "FICTUS_MAX_QUERY_FLOPS", "parameters", sweep_fine)
    cases = 1000 * FREQUENCY_FLOPS * n**3
    monkeypatch.setattr(ctx.settings, "max_query_flops", 0.9 * cases)
    _refused(client.post(f"/v1/models/{mid}/frequencies", json={"batch": {"k_theta": [470.0] * 1000}}),
             "FICTUS_MAX_QUERY_FLOPS", "batch", cases)
    assert client.post(f"/v1/models/{mid}/frequencies", json={"batch": {"k_theta": [470.0] * 800}}).status_code == 200
    # Jobs have their own limit; a refused job is not queued.
    jobs = client.get("/v1/jobs").json()["total"]
    monkeypatch.setattr(ctx.settings, "max_job_flops", 0.9 * sweep)
    _refused(client.post(f"/v1/models/{mid}/sweep-jobs", json={"parameters": {"k_theta": grid},
                                                              "flutter": {"flight": FLIGHT}}),
             "FICTUS_MAX_JOB_FLOPS", "parameters", sweep)
    mc = 64 * SWEEP_EIGS * EIG_FLOPS * N**3
    monkeypatch.setattr(ctx.settings, "max_job_flops", 0.9 * mc)
    _refused(client.post(f"/v1/models/{mid}/monte-carlo", json={
        "distributions": {"k_theta": {"kind": "uniform", "low": 100.0, "high": 900.0}}, "n_samples": 64,
        "flutter": {"flight": FLIGHT}}), "FICTUS_MAX_JOB_FLOPS", "n_samples", mc)
    assert client.get("/v1/jobs").json()["total"] == jobs


def test_responses_are_bounded_in_compute_and_memory(client, ctx, section_model, monkeypatch):  # noqa: ANN001, F811
    _defn, mid = section_model
    N_open = _states(client, mid, "open")
    N_closed = _states(client, mid, "closed")
    fr = 300 * 2 * 4 * LU_FLOPS * N_open**3
    monkeypatch.setattr(ctx.settings, "max_query_flops", 0.9 * fr)
    _refused(client.post(f"/v1/models/{mid}/frequency-response",
                         json={"dynamic_pressure": 2.0, "velocity": 2.0, "n_points": 300}),
             "FICTUS_MAX_QUERY_FLOPS", "n_points", fr)
    tr = 30.0 * N_closed**3 + 2.0 * 50_000 * N_closed**2
    monkeypatch.setattr(ctx.settings, "max_query_flops", 0.9 * tr)
    _refused(client.post(f"/v1/models/{mid}/time-response",
                         json={"dynamic_pressure": 1.0, "velocity": 1.4, "n_steps": 50_000}),
             "FICTUS_MAX_QUERY_FLOPS", "n_steps", tr)
    monkeypatch.setattr(ctx.settings, "max_query_flops", 1e11)
    monkeypatch.setattr(ctx.settings, "max_query_bytes", 24 * 50_000 * N_closed - 1)
    r = client.post(f"/v1/models/{mid}/time-response", json={"dynamic_pressure": 1.0, "velocity": 1.4, "n_steps": 50_000})
    is_problem(r, 413, "n_steps")
    assert r.json()["limit_name"] == "FICTUS_MAX_QUERY_BYTES" and r.json()["estimate_bytes"] == 24 * 50_000 * N_closed
    ok = client.post(f"/v1/models/{mid}/time-response", json={"dynamic_pressure": 1.0, "velocity": 1.4, "n_steps": 40_000})
    assert ok.status_code == 200, ok.text


def test_a_refinement_cap_lowered_by_the_budget_is_said_when_it_leaves_steps_ambiguous(client, ctx, aero_model,  # noqa: ANN001, F811
                                                                                       monkeypatch):
    """The stiff spring (2000 N m/rad) needs its search's refinement: with room for 15 grid points only, the
    answer reports the steps left ambiguous and says why; q_F still agrees with the unlimited search to its
    q_rtol (1e-6), since crossings are located on the roots.  Unlimited, nothing is left ambiguous."""
    _wing, _defn, mid = aero_model
    N = _states(client, mid)
    body = {"flight": FLIGHT, "variation": {"k_theta": 2000.0}}
    full = client.post(f"/v1/models/{mid}/flutter", json=body).json()
    assert full["unresolved_steps"] == 0 and not full["warnings"]
    pk = client.post(f"/v1/models/{mid}/flutter", json={**body, "method": "pk"}).json()
    assert pk["unresolved_steps"] == 0
    monkeypatch.setattr(ctx.settings, "max_query_flops", 16.0 * EIG_FLOPS * N**3)
    capped = client.post(f"/v1/models/{mid}/flutter", json=body).json()
    assert capped["unresolved_steps"] > 0
    (w,) = [w for w in capped["warnings"] if "unresolved_steps" in w]
    assert f"{capped['unresolved_steps']} step(s) ambiguous" in w and "FICTUS_MAX_QUERY_FLOPS" in w and f"{N} states" in w
    assert capped["flutter"]["dynamic_pressure"] == pytest.approx(full["flutter"]["dynamic_pressure"], rel=1e-6)
    assert capped["flutter"]["branch"] == full["flutter"]["branch"]
    # The client keeps both, and the command line prints the warning.
    parsed = FlutterResult.from_json(capped)
    assert parsed.unresolved_steps == capped["unresolved_steps"] and parsed.warnings == capped["warnings"]
    assert f"warning: {w}" in render_flutter(parsed)
    assert "warning:" not in render_flutter(FlutterResult.from_json(full))
    # The root-locus answer of the same case says so too (its search starts from 25 points).
    monkeypatch.setattr(ctx.settings, "max_query_flops", 1e12)
    locus = client.post(f"/v1/models/{mid}/root-locus", json=body).json()
    assert locus["unresolved_steps"] == 0 and not locus["warnings"]
    monkeypatch.setattr(ctx.settings, "max_query_flops", 28.0 * EIG_FLOPS * N**3)
    capped = client.post(f"/v1/models/{mid}/root-locus", json=body).json()
    assert capped["unresolved_steps"] > 0
    (w,) = [w for w in capped["warnings"] if "unresolved_steps" in w]
    assert f"{capped['unresolved_steps']} step(s) ambiguous" in w and "FICTUS_MAX_QUERY_FLOPS" in w
    assert "swapped" in w
