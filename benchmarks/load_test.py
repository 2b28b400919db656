"""Bounded loopback load test: concurrent frequency and flutter queries while builds run.

Starts a temporary embedded deployment (SQLite, local blobs), builds the
bundled example model (with aerodynamics), serves it with ``uvicorn
--workers 2``, starts one build worker, queues further builds, and then runs
``--clients`` asyncio clients for ``--duration`` seconds.  Each client has
its own API key (per-key rate limits apply as in production) and sends a mix
of frequency queries (``--flutter-share`` of the requests are flutter
queries) with a think time between requests.

Run::

    .venv/bin/python benchmarks/load_test.py --clients 50 --duration 60

Prints a table of request counts, errors and latency percentiles per kind;
exits non-zero when any request failed.

The clients are ``wrk`` connections when Debian's ``wrk`` is installed
(``--client auto``, the default): a C load generator adds no measurable
delay of its own, whereas 50 Python asyncio clients on the same 2 cores
inflate the tail latencies they measure.  ``--client python`` forces the
asyncio clients.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import re
import shutil
import subprocess
import tempfile
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._server import deployment, free_port, table  # noqa: E402

FLIGHT = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}


def _serve(env: dict[str, str], workers: int) -> tuple[subprocess.Popen, str]:
    port = free_port()
    full = {**os.environ, **env}
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "app.asgi:app", "--host", "127.0.0.1", "--port", str(port),
         "--log-level", "warning", "--no-access-log", "--workers", str(workers)],
        cwd=ROOT, env=full, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    deadline = time.time() + 60
    while time.time() < deadline:
        try:
            if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                return proc, base
        except httpx.HTTPError:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError("server did not start")


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()


async def _client(base: str, key: str, model_id: str, until: float, think: float, flutter_share: float,
                  rng: random.Random, out: dict[str, list[float]], errors: list[str]) -> None:
    async with httpx.AsyncClient(base_url=base, headers={"X-API-Key": key}, timeout=30.0) as c:
        await asyncio.sleep(rng.uniform(0, think))      # spread the first requests
        while time.perf_counter() < until:
            kind = "flutter" if rng.random() < flutter_share else "frequencies"
            k_theta = rng.uniform(50.0, 5000.0)
            body: dict[str, Any] = {"variation": {"k_theta": k_theta}}
            if kind == "flutter":
                body["flight"] = FLIGHT
            t0 = time.perf_counter()
            try:
                r = await c.post(f"/v1/models/{model_id}/{kind}", json=body)
                dt = time.perf_counter() - t0
                if r.status_code != 200:
                    errors.append(f"{kind}: HTTP {r.status_code} {r.text[:200]}")
                else:
                    out[kind].append(dt)
            except httpx.HTTPError as exc:
                errors.append(f"{kind}: {exc.__class__.__name__}: {exc}")
            await asyncio.sleep(rng.expovariate(1.0 / think) if think > 0 else 0)


_WRK_SCRIPT = """
wrk.method = "POST"
wrk.body = '{body}'
wrk.headers["Content-Type"] = "application/json"
wrk.headers["X-API-Key"] = "{key}"
math.randomseed({seed})
function delay() return math.random({lo}, {hi}) end
"""


def _parse_wrk(text: str, wall: float) -> dict[str, float]:
    """Requests, errors and latency percentiles from ``wrk --latency`` output."""
    unit = {"us": 1e-3, "ms": 1.0, "s": 1e3, "m": 6e4}

    def ms(tok: str) -> float:
        m = re.match(r"([\d.]+)(us|ms|s|m)$", tok)
        return float(m.group(1)) * unit[m.group(2)]

    pct = {int(p): ms(v) for p, v in re.findall(r"^\s+(50|75|90|99)%\s+(\S+)", text, re.M)}
    n = int(re.search(r"(\d+) requests in", text).group(1))
    bad = re.search(r"Non-2xx or 3xx responses: (\d+)", text)
    sock = re.search(r"Socket errors: connect (\d+), read (\d+), write (\d+), timeout (\d+)", text)
    errors = (int(bad.group(1)) if bad else 0) + (sum(int(x) for x in sock.groups()) if sock else 0)
    mx = re.search(r"Latency\s+\S+\s+\S+\s+(\S+)", text)
    return {"n": n, "errors": errors, "p50_ms": pct.get(50, float("nan")), "p99_ms": pct.get(99, float("nan")),
            "max_ms": ms(mx.group(1)) if mx else float("nan"), "rps": n / wall}


def _wrk_clients(base: str, key: str, model_id: str, duration: float, clients: int, think_ms: float,
                 flutter_share: float, seed: int) -> dict[str, dict[str, float]]:
    """Run ``clients`` wrk connections (a ``flutter_share`` of them sending flutter queries)."""
    import json

    n_fl = max(1, round(clients * flutter_share)) if flutter_share > 0 else 0
    plan = {"frequencies": (clients - n_fl, {"variation": {"k_theta": 100.0}}, "frequencies"),
            "flutter": (n_fl, {"variation": {}, "flight": FLIGHT}, "flutter")}
    procs = {}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        for kind, (conns, body, path) in plan.items():
            if conns == 0:
                continue
            script = Path(d) / f"{kind}.lua"
            lo, hi = int(0.5 * think_ms), int(1.5 * think_ms)
            script.write_text(_WRK_SCRIPT.format(body=json.dumps(body), key=key, seed=seed, lo=lo, hi=hi))
            procs[kind] = subprocess.Popen(
                ["wrk", "-t1", f"-c{conns}", f"-d{int(duration)}s", "--timeout", "30s", "--latency", "-s", str(script),
                 f"{base}/v1/models/{model_id}/{path}"],
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            )
        outs = {kind: p.communicate()[0] for kind, p in procs.items()}
    wall = time.perf_counter() - t0
    return {kind: _parse_wrk(text, wall) for kind, text in outs.items()}


def run(clients: int = 50, duration: float = 60.0, think_ms: float = 500.0, flutter_share: float = 0.01,
        server_workers: int = 2, builds: int = 6, seed: int = 1, client: str = "auto") -> dict[str, Any]:
    """Run the load test; returns per-kind latencies (s), errors and build progress."""
    from app.cli.admin import load_example
    from app.db.models import Job
    from app.services.tenants import create_key, create_tenant
    from worker.loop import run_once

    with deployment() as (ctx, env):
        env = {**env, "FICTUS_LOG_JSON": "false", "PYTHONPATH": str(ROOT)}
        tid = create_tenant(ctx, "load")
        model_id = load_example(ctx, tid)
        if run_once(ctx) != "succeeded":
            raise RuntimeError("the example model did not build")
        keys = [create_key(ctx, tid, label=f"client-{i}")[1] for i in range(clients)]
        procs: list[subprocess.Popen] = []
        try:
            srv, base = _serve(env, server_workers)
            procs.append(srv)
            procs.append(subprocess.Popen([sys.executable, "-m", "worker"], cwd=ROOT, env={**os.environ, **env},
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            job_ids = _queue_builds(ctx, tid, builds)
            # Warm every server process's model cache (one load each from the blob store):
            # a fresh connection per request lets the kernel spread them over the processes.
            for _ in range(8 * server_workers):
                with httpx.Client(base_url=base, headers={"X-API-Key": keys[0]}, timeout=30) as c:
                    c.post(f"/v1/models/{model_id}/frequencies", json={"variation": {"k_theta": 100.0}})
                    c.post(f"/v1/models/{model_id}/flutter", json={"variation": {}, "flight": FLIGHT})
            out: dict[str, list[float]] = {"frequencies": [], "flutter": []}
            errors: list[str] = []
            rng = random.Random(seed)
            if client == "wrk" or (client == "auto" and shutil.which("wrk")):
                # One key for all connections: the per-key limit (200/s) is far above the offered ~100/s.
                stats = _wrk_clients(base, keys[0], model_id, duration, clients, think_ms, flutter_share, seed)
                with ctx.db.session() as s:
                    _wait_builds(ctx, job_ids)
                    statuses = [s.get(Job, j).status for j in job_ids]
                return {"stats": stats, "errors": [f"{k}: {v['errors']} failed" for k, v in stats.items() if v["errors"]],
                        "wall_s": duration, "clients": clients, "client": "wrk",
                        "builds": {st: statuses.count(st) for st in set(statuses)}}

            async def main() -> None:
                until = time.perf_counter() + duration
                await asyncio.gather(*[
                    _client(base, keys[i], model_id, until, think_ms / 1e3, flutter_share,
                            random.Random(rng.random()), out, errors) for i in range(clients)
                ])

            t0 = time.perf_counter()
            asyncio.run(main())
            wall = time.perf_counter() - t0
            with ctx.db.session() as s:
                statuses = [s.get(Job, j).status for j in job_ids]
        finally:
            _stop(procs)
    return {"latency": out, "errors": errors, "wall_s": wall, "clients": clients, "client": "python",
            "builds": {st: statuses.count(st) for st in set(statuses)}}


def _wait_builds(ctx, job_ids: list[str], timeout: float = 120.0) -> None:  # noqa: ANN001
    from app.db.models import Job

    end = time.time() + timeout
    while time.time() < end:
        with ctx.db.session() as s:
            if all(s.get(Job, j).status in ("succeeded", "failed") for j in job_ids):
                return
        time.sleep(0.5)


def _queue_builds(ctx, tenant_id: str, n: int) -> list[str]:  # noqa: ANN001
    """Distinct builds of the example structure (no aero) for the worker to chew on during the load."""
    from app.examples.bundled import example_definition, example_wing
    from app.schemas.models import ModelCreate
    from app.services.models import create_model
    from app.services.structures import store_structure

    wing = example_wing()
    st = store_structure(ctx, tenant_id, wing.K, wing.M, labels=np.asarray(wing.dof_labels, dtype=np.int64))
    ids = []
    for i in range(n):
        d = example_definition(st.row.id, wing)
        d["n_modes"] = 8 + i % 6
        d["basic"] = {"k_theta": 200.0 + 50.0 * i}
        _m, job, _ = create_model(ctx, tenant_id, ModelCreate.model_validate(d))
        ids.append(job.id)
    return ids


def summarize(res: dict[str, Any]) -> tuple[str, dict[str, dict[str, float]]]:
    rows, stats = [], {}
    for kind, s in res.get("stats", {}).items():
        stats[kind] = s
        rows.append([kind, s["n"], s["errors"], f"{s['rps']:.0f}", f"{s['p50_ms']:.1f}", f"{s['p99_ms']:.1f}", f"{s['max_ms']:.1f}"])
    for kind, lat in res.get("latency", {}).items():
        a = np.asarray(lat) * 1e3
        n_err = sum(1 for e in res["errors"] if e.startswith(kind))
        s = {"n": int(a.size), "errors": n_err,
             "p50_ms": float(np.percentile(a, 50)) if a.size else float("nan"),
             "p99_ms": float(np.percentile(a, 99)) if a.size else float("nan"),
             "max_ms": float(a.max()) if a.size else float("nan"),
             "rps": a.size / res["wall_s"]}
        stats[kind] = s
        rows.append([kind, s["n"], n_err, f"{s['rps']:.0f}", f"{s['p50_ms']:.1f}", f"{s['p99_ms']:.1f}", f"{s['max_ms']:.1f}"])
    title = (f"Load test: {res['clients']} {res['client']} clients for {res['wall_s']:.0f} s on loopback "
             f"(builds during the run: {res['builds']})")
    return table(title, ["query", "requests", "errors", "req/s", "p50 ms", "p99 ms", "max ms"], rows), stats


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--clients", type=int, default=50)
    p.add_argument("--duration", type=float, default=60.0, help="seconds")
    p.add_argument("--think-ms", type=float, default=500.0, help="mean pause between a client's requests")
    p.add_argument("--flutter-share", type=float, default=0.01)
    p.add_argument("--server-workers", type=int, default=2)
    p.add_argument("--builds", type=int, default=6, help="builds queued for the worker during the run")
    p.add_argument("--client", choices=("auto", "wrk", "python"), default="auto")
    a = p.parse_args(argv)
    res = run(a.clients, a.duration, a.think_ms, a.flutter_share, a.server_workers, a.builds, client=a.client)
    text, _ = summarize(res)
    print(text)
    for e in res["errors"][:10]:
        print("error:", e)
    return 1 if res["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
