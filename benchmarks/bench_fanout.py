"""Sweep and Monte-Carlo jobs spread over worker processes: wall time with 1 and with N workers.

    python benchmarks/bench_fanout.py [--points 100000] [--flutter-points 8000] [--workers 2]

One embedded deployment (SQLite, WAL) with the example wing+store model
(14 FM modes + 8 Minimum-State lags).  Each job is queued, then ``--workers``
``python -m worker`` processes are started and the time until the job has
succeeded is measured; every worker runs its flutter sweeps on one thread
(``FICTUS_SWEEP_THREADS=1``) and one BLAS thread, so N workers use N cores.
The ratio column is the N-worker time over the 1-worker time of the same
job in the same run (target: <= 0.6 with 2 workers on a 2-core machine),
and the merged results are checked to be identical.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from _server import ROOT, deployment, table  # noqa: I001

FLIGHT = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}


def _run(ctx, env, tid: str, kind: str, mid: str, params: dict, workers: int) -> tuple[float, dict]:  # noqa: ANN001
    from app.db.models import Job
    from app.services import jobs as jobq

    with ctx.db.session() as s:
        job = jobq.enqueue(s, tenant_id=tid, kind=kind, model_id=mid, params=params, max_attempts=3)
        s.flush()
        jid = job.id
    full = {**os.environ, **env, "FICTUS_SWEEP_THREADS": "1", "FICTUS_BLAS_THREADS": "1", "FICTUS_WORKER_NICE": "0",
            "FICTUS_POLL_SECONDS": "0.05"}
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-m", "worker"], cwd=ROOT, env=full,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(workers)]
    try:
        while True:
            with ctx.db.session(immediate=False) as s:
                j = s.get(Job, jid)
                status, result = j.status, j.result
            if status in jobq.TERMINAL:
                break
            time.sleep(0.05)
        dt = time.perf_counter() - t0
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(30)
    if status != "succeeded":
        raise RuntimeError(f"{kind} job {jid} ended {status}")
    return dt, result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=100_000, help="Variations of the frequency sweep.")
    ap.add_argument("--flutter-points", type=int, default=8000, help="Variations of the flutter sweep.")
    ap.add_argument("--samples", type=int, default=8192, help="Samples of the Monte-Carlo flutter job.")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--part", type=int, default=2048, help="Points per part (FICTUS_SWEEP_PART_POINTS).")
    args = ap.parse_args()

    from app.examples.bundled import example_aero, example_definition, example_wing
    from app.schemas.models import ModelCreate
    from app.services.aero import store_aero
    from app.services.models import create_model
    from app.services.structures import store_structure
    from app.services.tenants import create_tenant
    from worker.loop import run_once

    wing = example_wing()
    with deployment() as (ctx, env):
        env = {**env, "FICTUS_SWEEP_PART_POINTS": str(args.part)}
        tid = create_tenant(ctx, "bench")
        st = store_structure(ctx, tid, wing.K, wing.M, labels=np.asarray(wing.dof_labels))
        aero, _ = store_aero(ctx, tid, **example_aero(wing))
        defn = example_definition(st.row.id, wing, aero.id)
        defn["aero"]["rfa"] = {"method": "minimum_state", "n_lags": 8}
        model, _, _ = create_model(ctx, tid, ModelCreate.model_validate(defn))
        assert run_once(ctx) == "succeeded"
        mid = model.id
        grid = lambda n: (wing.k_theta * np.geomspace(0.03, 21.0, n)).tolist()  # noqa: E731
        jobs = [
            (f"frequency sweep, {args.points} variations", "sweep",
             {"parameters": {"k_theta": grid(args.points)}, "n_modes": 7}),
            (f"flutter sweep, {args.flutter_points} variations", "sweep",
             {"parameters": {"k_theta": grid(args.flutter_points)}, "frequencies": False, "flutter": {"flight": FLIGHT}}),
            (f"Monte-Carlo flutter, {args.samples} samples", "monte_carlo",
             {"distributions": {"k_theta": {"kind": "lognormal", "median": wing.k_theta, "sigma_ln": 0.5}},
              "n_samples": args.samples, "seed": 1, "q_limit": 3000.0, "flutter": {"flight": FLIGHT}}),
        ]
        rows = []
        for label, kind, params in jobs:
            t1, r1 = _run(ctx, env, tid, kind, mid, params, 1)
            tn, rn = _run(ctx, env, tid, kind, mid, params, args.workers)
            same = "yes" if r1 == rn else "NO"
            rows.append([label, f"{t1:.2f}", f"{tn:.2f}", f"{tn / t1:.2f}", same])
    print(table(f"Fanned-out jobs: 1 worker vs {args.workers} workers ({os.cpu_count()} CPUs, part = {args.part} points)",
                ["job", "1 worker s", f"{args.workers} workers s", "ratio", "identical result"], rows))


if __name__ == "__main__":
    main()
