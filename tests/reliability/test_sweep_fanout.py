"""Sweep and Monte-Carlo jobs fanned out into parts: same result as one piece, progress, cancel, exactly once."""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest

from app.db.models import Job, utcnow
from app.services import jobs as jobq
from tests.api.test_aero_stability import aero_model  # noqa: F401  (fixture)
from worker.loop import run_job, run_once

FLIGHT = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}


def _drain(ctx, limit: int = 200) -> list[str]:  # noqa: ANN001
    kinds = []
    for _ in range(limit):
        lease = jobq.claim(ctx, "w-test")
        if lease is None:
            return kinds
        kinds.append(lease.kind)
        run_job(ctx, lease)
    raise AssertionError("the queue did not drain")


def _job(ctx, job_id: str) -> Job:  # noqa: ANN001
    with ctx.db.session() as s:
        job = s.get(Job, job_id)
        s.expunge(job)
        return job


def test_a_fanned_out_sweep_equals_the_sweep_in_one_piece(client, ctx, aero_model):  # noqa: ANN001, F811
    wing, _defn, mid = aero_model
    body = {"parameters": {"k_theta": (wing.k_theta * np.geomspace(0.05, 15.0, 23)).tolist()},
            "flutter": {"flight": FLIGHT}, "n_modes": 5}
    whole = client.post(f"/v1/models/{mid}/sweep-jobs", json=body).json()["id"]
    assert run_once(ctx) == "succeeded"
    ctx.settings.sweep_part_points = 4
    split = client.post(f"/v1/models/{mid}/sweep-jobs", json=body).json()["id"]
    kinds = _drain(ctx)
    assert kinds == ["sweep"] + ["sweep_part"] * 6 + ["sweep_merge"], kinds
    a, b = _job(ctx, whole), _job(ctx, split)
    assert b.status == "succeeded" and b.n_parts == 6 and b.parts_done == 6 and b.progress_percent == 100.0
    assert a.result == b.result, "the merged parts must equal the one-piece result exactly"
    assert any(x is not None for x in b.result["flutter_dynamic_pressure"])
    got = client.get(f"/v1/jobs/{split}").json()
    assert got["parts"] == 6 and got["parts_done"] == 6 and got["status"] == "succeeded"
    csv = client.get(f"/v1/jobs/{split}/download", params={"format": "csv"})
    assert csv.status_code == 200 and len(csv.text.strip().splitlines()) == 24


def test_progress_counts_parts_and_cancel_stops_the_rest(client, ctx, aero_model):  # noqa: ANN001, F811
    wing, _defn, mid = aero_model
    ctx.settings.sweep_part_points = 3
    body = {"parameters": {"k_theta": (wing.k_theta * np.geomspace(0.1, 10.0, 12)).tolist()}, "n_modes": 4}
    jid = client.post(f"/v1/models/{mid}/sweep-jobs", json=body).json()["id"]
    assert run_once(ctx) == "succeeded"          # the fan-out itself
    assert run_once(ctx) == "succeeded"          # part 0
    mid_way = client.get(f"/v1/jobs/{jid}").json()
    assert mid_way["status"] == "running" and mid_way["parts"] == 4 and mid_way["parts_done"] == 1
    assert mid_way["progress_percent"] == pytest.approx(25.0)
    jobq.request_cancel(ctx, _job(ctx, jid).tenant_id, jid)
    assert run_once(ctx) is None, "no part runs after the cancel"
    with ctx.db.session() as s:
        parts = s.query(Job).filter(Job.parent_id == jid).order_by(Job.part_index).all()
        assert [p.status for p in parts] == ["succeeded", "cancelled", "cancelled", "cancelled"]
        assert s.get(Job, jid).status == "cancelled"


def test_a_part_whose_lease_expired_counts_once(client, ctx, aero_model):  # noqa: ANN001, F811
    wing, _defn, mid = aero_model
    ctx.settings.sweep_part_points = 5
    body = {"parameters": {"k_theta": (wing.k_theta * np.geomspace(0.1, 10.0, 10)).tolist()}, "n_modes": 4}
    jid = client.post(f"/v1/models/{mid}/sweep-jobs", json=body).json()["id"]
    assert run_once(ctx) == "succeeded"
    stale = jobq.claim(ctx, "w-dead")                      # a worker that dies mid-part
    assert stale is not None and stale.kind == "sweep_part"
    with ctx.db.session() as s:
        s.get(Job, stale.job_id).lease_expires_at = utcnow() - timedelta(seconds=1)
    _drain(ctx)
    assert run_job(ctx, stale) == "fenced", "the dead worker's late result is refused"
    job = _job(ctx, jid)
    assert job.status == "succeeded" and job.parts_done == 2
    with ctx.db.session() as s:
        assert s.query(Job).filter(Job.parent_id == jid, Job.kind == "sweep_merge").count() == 1
    assert len(job.result["frequency_hz"]) == 10


def test_monte_carlo_probability_matches_quadrature_of_the_flutter_curve(client, ctx, aero_model):  # noqa: ANN001, F811
    """One lognormal stiffness: P(q_inst < q_lim) = the probability mass where the deterministic curve is below q_lim.

    The reference integrates the lognormal density over the k_theta intervals where
    the service's own flutter-vs-k_theta curve (161 log-spaced points over +-4.5
    sigma, interval ends placed by linear interpolation in log k_theta) is below
    q_lim.  The Monte-Carlo estimate (1024 Sobol samples in 2 parts) must lie
    within its 95 % interval widened by 0.01 for the reference's resolution.
    """
    from scipy import stats

    wing, _defn, mid = aero_model
    median, s_ln = 0.5 * wing.k_theta, 0.5
    x = np.linspace(-4.5 * s_ln, 4.5 * s_ln, 161)
    ks = median * np.exp(x)
    sweep = client.post(f"/v1/models/{mid}/sweep-jobs",
                        json={"parameters": {"k_theta": ks.tolist()}, "frequencies": False, "flutter": {"flight": FLIGHT}})
    assert run_once(ctx) == "succeeded"
    res = _job(ctx, sweep.json()["id"]).result
    qf = np.array([np.nan if v is None else v for v in res["flutter_dynamic_pressure"]])
    qd = np.array([np.nan if v is None else v for v in res["divergence_dynamic_pressure"]])
    q_inst = np.fmin(qf, qd)
    assert np.isfinite(q_inst).all(), "every stiffness has an onset in range (else the reference needs care)"
    # The limit lies on the flutter curve, below the divergence plateau: q_D changes by parts in 1e9 over
    # the whole spring range, so a limit on it would make the probability hinge on differences of q_D far
    # below the crossing tolerance.
    below = q_inst < 0.999 * np.max(q_inst)
    assert 0.2 < np.mean(below) < 0.8
    q_lim = float(np.quantile(q_inst[below], 0.8))
    g = q_inst - q_lim
    # Ends of the intervals where g < 0, by linear interpolation between grid points.
    cuts = [x[i] - g[i] * (x[i + 1] - x[i]) / (g[i + 1] - g[i]) for i in range(x.size - 1) if (g[i] < 0) != (g[i + 1] < 0)]
    ends = np.concatenate([[-np.inf], cuts, [np.inf]])
    cdf = stats.norm(scale=s_ln).cdf(ends)
    inside = [g[0] < 0]
    for _ in cuts:
        inside.append(not inside[-1])
    p_ref = float(np.sum(np.diff(cdf)[np.array(inside)]))
    assert 0.05 < p_ref < 0.95

    ctx.settings.sweep_part_points = 512
    mc = client.post(f"/v1/models/{mid}/monte-carlo", json={
        "distributions": {"k_theta": {"kind": "lognormal", "median": median, "sigma_ln": s_ln}},
        "n_samples": 1024, "sampling": "sobol", "seed": 3, "q_limit": q_lim, "flutter": {"flight": FLIGHT}})
    assert mc.status_code == 202, mc.text
    kinds = _drain(ctx)
    assert kinds == ["monte_carlo", "monte_carlo_part", "monte_carlo_part", "monte_carlo_merge"], kinds
    out = client.get(f"/v1/jobs/{mc.json()['id']}").json()
    assert out["status"] == "succeeded", out
    p = out["result"]["probability_below_q_limit"]
    assert p["lower"] - 0.01 <= p_ref <= p["upper"] + 0.01, (p, p_ref)
    assert abs(p["probability"] - p_ref) < 0.04, (p, p_ref)
    assert out["result"]["n_samples"] == 1024 and sum(out["result"]["histogram"]["counts"]) > 0
    csv = client.get(f"/v1/jobs/{mc.json()['id']}/download", params={"format": "csv"})
    rows = csv.text.strip().splitlines()
    assert rows[0].startswith(",".join(out["result"]["all_parameters"])) and len(rows) == 1025


def test_monte_carlo_bad_requests(client, ctx, aero_model):  # noqa: ANN001, F811
    from tests.helpers import is_problem

    _wing, _defn, mid = aero_model
    url = f"/v1/models/{mid}/monte-carlo"
    ok = {"distributions": {"k_theta": {"kind": "normal", "mean": 470.0, "std": 20.0}}, "flutter": {"flight": FLIGHT}}
    is_problem(client.post(url, json={**ok, "distributions": {"nope": ok["distributions"]["k_theta"]}}), 422, "distributions")
    is_problem(client.post(url, json={**ok, "distributions": {"k_theta": {"kind": "normal", "mean": 470.0}}}), 422, "distributions")
    is_problem(client.post(url, json={**ok, "n_samples": 10**9}), 422, "n_samples")
    is_problem(client.post(url, json={**ok, "correlation": [[1.0, 0.5], [0.5, 1.0]]}), 422, "correlation")
    is_problem(client.post(url, json={**ok, "fixed": {"k_theta": 1.0}}), 422, "fixed")
    is_problem(client.post(url, json={**ok, "flutter": {**ok["flutter"], "method": "pk"}}), 422, "method")
