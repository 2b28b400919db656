"""Sweep and Monte-Carlo jobs, fanned out into parts that any worker on any host can run.

A job with more points than ``sweep_part_points`` becomes the parent of
part jobs (:func:`app.services.jobs.fan_out`); each part solves a contiguous
slice of the points, stores its per-point arrays as a content-addressed
blob, and counts itself on the parent in its completion transaction.  After
the last part a merge job concatenates the slices in part order and
completes the parent with the same result, bit for bit, that one worker
gives: every point's answer depends on that point and its part alone
(:func:`app.services.stability.sweep_points`).  Within a part, flutter
sweeps continue the crossings along the points
(:func:`app.numerics.stability.flutter_sweep`), so a point's answer may
differ between part sizes, within the crossing tolerance ``q_rtol``.

Parts are ordinary jobs: leases, retries after a crash, cancellation (the
parent's cancel reaches its parts) and the fair queue apply to each of them,
so a long sweep from one tenant delays another tenant's work by at most one
part.  A part regenerates its points from the parent's parameters (the
sweep grid, or the Monte-Carlo draw with its seed), so the queue never
carries the point lists.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from app.db.models import Job, register_blob
from app.errors import InvalidInput
from app.schemas.monte_carlo import MonteCarloQuery
from app.schemas.stability import SweepQuery
from app.services import jobs as jobq
from app.services import stability as stab
from app.services.context import Context
from app.services.queries import CachedModel, load_reduced

log = logging.getLogger("fictus.worker")

Progress = Callable[[str, float], None]

PART_KIND = {"sweep": "sweep_part", "monte_carlo": "monte_carlo_part"}
"""Kind of the part jobs of each fanned-out job kind."""
MERGE_KIND = {"sweep": "sweep_merge", "monte_carlo": "monte_carlo_merge"}
"""Kind of the merge job of each fanned-out job kind."""
KINDS = tuple(PART_KIND) + tuple(PART_KIND.values()) + tuple(MERGE_KIND.values())
"""Every job kind this module runs."""


# --------------------------------------------------------------------------- points of a job

def _points(entry: CachedModel, kind: str, params: dict[str, Any]) -> tuple[dict[str, Any], np.ndarray, dict[str, Any]]:
    """(what to solve per point, variation rows, fields of the result that describe the points) of a job."""
    if kind == "sweep":
        body = SweepQuery.model_validate(params)
        names, vals, shape = stab.sweep_grid(entry, body)
        head = {"parameters": names, "shape": list(shape), "all_parameters": entry.names,
                "flight": None if body.flutter is None else body.flutter.flight}
        return {"frequencies": body.frequencies, "n_modes": body.n_modes, "flutter": body.flutter}, vals, head
    mc = MonteCarloQuery.model_validate(params)
    vals, samples = monte_carlo_values(entry, mc)
    return {"frequencies": False, "flutter": mc.flutter}, vals, {
        "parameters": list(mc.distributions), "all_parameters": entry.names,
        "replicate": samples.replicate, "sampling": samples.method}


def monte_carlo_values(entry: CachedModel, mc: MonteCarloQuery):  # noqa: ANN201
    """Variation rows of a Monte-Carlo job: the basic case, ``fixed`` values, then the drawn parameters."""
    from app.numerics.sampling import correlation_from_covariance, draw

    index = {n: i for i, n in enumerate(entry.names)}
    unknown = [n for n in list(mc.distributions) + list(mc.fixed) if n not in index]
    if unknown:
        raise InvalidInput(f"unknown variation name(s) {unknown}; this model has {entry.names}",
                           field="distributions")
    names = list(mc.distributions)
    marginals = [d.marginal() for d in mc.distributions.values()]
    C = mc.correlation
    if mc.covariance is not None:
        if any(m.kind != "normal" for m in marginals):
            raise InvalidInput("covariance applies to normal distributions only; give 'correlation' instead",
                               field="covariance")
        try:
            C, std = correlation_from_covariance(mc.covariance)
        except ValueError as exc:
            raise InvalidInput(str(exc), field="covariance") from None
        marginals = [type(m)(m.kind, m.a, float(s), m.lo, m.hi) for m, s in zip(marginals, std)]
    try:
        samples = draw(marginals, C, mc.n_samples, method=mc.sampling, seed=mc.seed)
    except ValueError as exc:
        field = "correlation" if str(exc).startswith("correlation") else "distributions"
        raise InvalidInput(str(exc), field=field) from None
    vals = np.tile(entry.basic, (samples.values.shape[0], 1))
    for n, v in mc.fixed.items():
        vals[:, index[n]] = v
    for j, n in enumerate(names):
        vals[:, index[n]] = samples.values[:, j]
    return vals, samples


def part_ranges(n: int, size: int) -> list[dict[str, int]]:
    """Contiguous ``[start, stop)`` slices of ``n`` points, ``size`` at most each."""
    return [{"start": i, "stop": min(i + size, n)} for i in range(0, n, size)]


# --------------------------------------------------------------------------- the job kinds

def run(ctx: Context, lease: jobq.Lease, progress: Progress) -> bool:
    """Run a sweep / Monte-Carlo job, one of its parts, or its merge; False when the lease was lost."""
    if lease.kind in PART_KIND:
        return _run_top(ctx, lease, progress)
    if lease.kind in PART_KIND.values():
        return _run_part(ctx, lease, progress)
    return _run_merge(ctx, lease, progress)


def _run_top(ctx: Context, lease: jobq.Lease, progress: Progress) -> bool:
    entry = load_reduced(ctx, lease.tenant_id, lease.model_id)
    what, vals, head = _points(entry, lease.kind, lease.params)
    head["units"] = stab._model_units(ctx, lease.tenant_id, lease.model_id, entry)
    head["warnings"] = stab.rfa_warnings(entry)
    size = ctx.settings.sweep_part_points
    if vals.shape[0] > size:
        return jobq.fan_out(ctx, lease, PART_KIND[lease.kind], part_ranges(vals.shape[0], size))
    points = stab.sweep_points(ctx, entry, vals, progress=progress, **what)
    result, blob = _store(ctx, lease.kind, lease.model_id, lease.params, vals, head, points)

    def apply(s) -> None:  # noqa: ANN001
        _attach(s, lease.job_id, blob)

    return jobq.complete(ctx, lease, result, apply)


def _store(ctx: Context, kind: str, model_id: str, params: dict[str, Any], vals: np.ndarray, head: dict[str, Any],
           points: dict[str, np.ndarray]) -> tuple[dict[str, Any], tuple[str, int] | None]:
    """The job's JSON result and, for Monte-Carlo, the blob (sha, size) holding every sample."""
    if kind == "sweep":
        out = {"model_id": model_id, "parameters": head["parameters"], "shape": head["shape"],
               "values": vals.tolist(), "all_parameters": head["all_parameters"], "units": head["units"],
               **stab.sweep_points_json(points)}
        if "q_F" in points:
            out["warnings"] = stab.with_start_warning(head["warnings"], points, head["flight"],
                                                      (head["units"] or {}).get("dynamic_pressure"))
        return out, None
    result = monte_carlo_result(model_id, MonteCarloQuery.model_validate(params), vals, head, points)
    return result, ctx.blobs.put_arrays({"values": vals, **points})


def _attach(s, job_id: str, blob: tuple[str, int] | None) -> None:  # noqa: ANN001
    """Keep a result blob on its job, in the completion transaction."""
    if blob is None:
        return
    sha, size = blob
    register_blob(s, sha, size)
    s.get(Job, job_id).result_sha256 = sha


def _parent(ctx: Context, job_id: str) -> Job:
    with ctx.db.session(immediate=False) as s:
        job = s.get(Job, job_id)
        parent = s.get(Job, job.parent_id) if job is not None and job.parent_id else None
        if parent is None:
            raise InvalidInput(f"job {job_id} is not part of a fanned-out job", field="job_id")
        s.expunge(parent)
        return parent


def _run_part(ctx: Context, lease: jobq.Lease, progress: Progress) -> bool:
    parent = _parent(ctx, lease.job_id)
    entry = load_reduced(ctx, lease.tenant_id, lease.model_id)
    what, vals, _head = _points(entry, parent.kind, parent.params)
    start, stop = int(lease.params["start"]), int(lease.params["stop"])
    points = stab.sweep_points(ctx, entry, vals[start:stop], progress=progress, **what)
    blob = ctx.blobs.put_arrays(points)

    def apply(s) -> None:  # noqa: ANN001
        _attach(s, lease.job_id, blob)
        jobq.part_done(s, s.get(Job, lease.job_id), MERGE_KIND[parent.kind])

    return jobq.complete(ctx, lease, {"points": stop - start}, apply)


def _run_merge(ctx: Context, lease: jobq.Lease, progress: Progress) -> bool:
    from sqlalchemy import select

    parent = _parent(ctx, lease.job_id)
    with ctx.db.session(immediate=False) as s:
        shas = list(s.scalars(select(Job.result_sha256).where(Job.parent_id == parent.id,
                                                              Job.kind == PART_KIND[parent.kind])
                              .order_by(Job.part_index)))
    if any(sha is None for sha in shas) or len(shas) != parent.n_parts:
        raise RuntimeError(f"job {parent.id}: {len(shas)} part results for {parent.n_parts} parts")
    progress("merging", 50.0)
    parts = [ctx.blobs.get_arrays(sha) for sha in shas]
    points = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    entry = load_reduced(ctx, lease.tenant_id, lease.model_id)
    _what, vals, head = _points(entry, parent.kind, parent.params)
    head["units"] = stab._model_units(ctx, lease.tenant_id, lease.model_id, entry)
    head["warnings"] = stab.rfa_warnings(entry)
    result, blob = _store(ctx, parent.kind, parent.model_id, parent.params, vals, head, points)

    def apply(s) -> None:  # noqa: ANN001
        from app.db.models import utcnow

        top = s.get(Job, parent.id)
        if top is None or top.status in jobq.TERMINAL:
            return
        _attach(s, parent.id, blob)
        now = utcnow()
        top.status, top.result, top.error = "succeeded", result, None
        top.progress_stage, top.progress_percent = "done", 100.0
        top.finished_at = top.updated_at = now

    return jobq.complete(ctx, lease, {"merged_parts": len(parts)}, apply)


# --------------------------------------------------------------------------- results

def monte_carlo_result(model_id: str, mc: MonteCarloQuery, vals: np.ndarray, head: dict[str, Any],
                       points: dict[str, np.ndarray]) -> dict[str, Any]:
    """Distribution of q_F and f_F, and the probability of an instability below ``q_limit``.

    The instability dynamic pressure of a sample is the lower of its flutter
    and divergence onsets, or the flight range's low end for a sample already
    unstable there (no onset in the flight range counts as none).
    """
    from app.numerics.sampling import exceedance, quantiles

    q_F, f_F, q_D = points["q_F"], points["f_F_hz"], points["q_D"]
    start = np.asarray(points.get("unstable_at_start", np.zeros(q_F.shape, bool)), dtype=bool)
    q_inst = np.where(start, stab.flight_q_lo(mc.flutter.flight), np.fmin(q_F, q_D))
    out: dict[str, Any] = {
        "model_id": model_id,
        "parameters": head["parameters"],
        "all_parameters": head["all_parameters"],
        "units": head["units"],
        "warnings": head["warnings"],
        "n_samples": int(vals.shape[0]),
        "sampling": head["sampling"],
        "seed": mc.seed,
        "n_flutter": int(np.isfinite(q_F).sum()),
        "n_divergence": int(np.isfinite(q_D).sum()),
        "n_unstable_at_start": int(start.sum()),
        "n_stable_in_range": int((~np.isfinite(q_inst)).sum()),
        "flutter_dynamic_pressure": quantiles(q_F),
        "flutter_frequency_hz": quantiles(f_F),
        "instability_dynamic_pressure": quantiles(q_inst),
        "histogram": _histogram(q_inst, mc.histogram_bins),
        "samples_download": "GET /v1/jobs/{job_id}/download?format=csv",
    }
    out["warnings"] = stab.with_start_warning(out["warnings"], points, mc.flutter.flight,
                                              (head["units"] or {}).get("dynamic_pressure"), what="samples",
                                              then="; they count as instabilities at that q")
    if mc.q_limit is not None:
        failed = np.isfinite(q_inst) & (q_inst < mc.q_limit)
        out["probability_below_q_limit"] = {"q_limit": mc.q_limit,
                                            **exceedance(failed, np.asarray(head["replicate"]), head["sampling"],
                                                         mc.confidence)}
    return out


def _histogram(x: np.ndarray, bins: int) -> dict[str, Any]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"edges": [], "counts": []}
    counts, edges = np.histogram(x, bins=bins)
    return {"edges": edges.tolist(), "counts": counts.tolist()}


def monte_carlo_csv(result: dict[str, Any], arrays: dict[str, np.ndarray]) -> bytes:
    """One row per sample: the variation values, q_F, f_F, flutter mode, q_D (empty: none in range) and whether
    the sample is unstable at the flight range's low end."""
    q_unit = (result.get("units") or {}).get("dynamic_pressure")
    q = (lambda name: f"{name} [{q_unit}]") if q_unit else (lambda name: name)  # noqa: E731
    cols = list(result["all_parameters"]) + [q("flutter_dynamic_pressure"), "flutter_frequency_hz", "flutter_mode",
                                             q("divergence_dynamic_pressure"), "unstable_at_start"]
    fl = lambda x: repr(float(x)) if np.isfinite(x) else ""  # noqa: E731
    lines = [",".join(cols)]
    start = arrays.get("unstable_at_start", np.zeros(len(arrays["q_F"]), bool))
    for row, q, f, m, d, u in zip(arrays["values"], arrays["q_F"], arrays["f_F_hz"], arrays["mode"], arrays["q_D"],
                                  start):
        lines.append(",".join([*(repr(float(v)) for v in row), fl(q), fl(f), str(int(m)) if m >= 0 else "", fl(d),
                               "true" if u else "false"]))
    return ("\n".join(lines) + "\n").encode()
