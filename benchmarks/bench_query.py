"""Frequency queries over HTTP, warm: latency, throughput, batches, and direct/FM ratio.

    python benchmarks/bench_query.py [--dof 100000] [--requests 2000]

Builds the example wing model and a generated plate-like model of ``--dof``
DOFs in a temporary embedded deployment, starts uvicorn on loopback, and
measures, in the same run, the FM query against a direct full-order
re-analysis (new eigen solution of K+ΔK, M) of the same variation.

The 10^4-case batch is timed ``--batch-repeats`` times, each time over HTTP,
in-process (the numerics alone) and as one stacked ``eigh`` of as many
n_f x n_f matrices, one after the other so that the three see the same load;
the table gives the fastest of each and their ratios (on a shared machine the
ratio to the stacked eigh is the number to compare between runs), and the
same in CPU time: the server process's for the HTTP request (with psutil),
this thread's for the eigh.
"""

from __future__ import annotations

import argparse
import statistics
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np

from _server import deployment, server, table  # noqa: I001


def _build(ctx, tenant_id, K, M, labels, defn_fn):  # noqa: ANN001, ANN202
    from app.schemas.models import ModelCreate
    from app.services.models import create_model
    from app.services.structures import store_structure
    from worker.loop import run_once

    st = store_structure(ctx, tenant_id, K, M, labels=labels)
    model, _, _ = create_model(ctx, tenant_id, ModelCreate.model_validate(defn_fn(st.row.id)))
    t0 = time.perf_counter()
    assert run_once(ctx) == "succeeded"
    return model.id, time.perf_counter() - t0


def _latencies(client: httpx.Client, url: str, bodies: list[dict]) -> list[float]:
    out = []
    for b in bodies:
        t0 = time.perf_counter()
        r = client.post(url, json=b)
        out.append(time.perf_counter() - t0)
        r.raise_for_status()
    return out


def _server_cpu() -> float:
    """CPU seconds used so far by the child processes (the uvicorn server), NaN without psutil."""
    try:
        import psutil
    except ImportError:
        return float("nan")
    total = 0.0
    for p in psutil.Process().children(recursive=True):
        try:
            t = p.cpu_times()
        except psutil.Error:
            continue
        total += t.user + t.system
    return total


def _batch_times(client: httpx.Client, url: str, ctx, tenant_id, model_id, batch, repeats: int):  # noqa: ANN001, ANN202
    """Fastest of ``repeats`` rounds of: the batch over HTTP (wall clock and the server's CPU time), its
    numerics in-process (Eqs. 16-23 and the error estimates), and the limit they approach, one stacked
    ``eigh`` of as many n_f x n_f symmetric matrices (wall clock and CPU time).

    CPU times do not count the time a loaded machine makes a process wait, so
    their ratio moves less with other work on the machine than the wall-clock one.
    """
    from app.services.queries import load_reduced, solve_frequencies, values_matrix

    entry = load_reduced(ctx, tenant_id, model_id)
    vals = values_matrix(entry, batch=batch["batch"])
    n_f = int(entry.reduced.n_f)
    A = np.random.default_rng(0).standard_normal((vals.shape[0], n_f, n_f))
    A = A @ np.swapaxes(A, 1, 2)
    t = {k: [] for k in ("http", "server_cpu", "num", "eig", "eig_cpu")}
    for _ in range(repeats):
        c0, t0 = _server_cpu(), time.perf_counter()
        r = client.post(url, json=batch)
        t["http"].append(time.perf_counter() - t0)
        t["server_cpu"].append(_server_cpu() - c0)
        r.raise_for_status()
        t0 = time.perf_counter()
        solve_frequencies(entry, vals, "batch", threshold=entry.threshold)
        t["num"].append(time.perf_counter() - t0)
        c0, t0 = time.thread_time(), time.perf_counter()
        np.linalg.eigh(A)
        t["eig"].append(time.perf_counter() - t0)
        t["eig_cpu"].append(time.thread_time() - c0)
    return {k: min(v) for k, v in t.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dof", type=int, default=100_000)
    ap.add_argument("--requests", type=int, default=2000)
    ap.add_argument("--n-modes", type=int, default=20)
    ap.add_argument("--batch-repeats", type=int, default=3, help="rounds of the 10^4-case batch timing (fastest kept)")
    args = ap.parse_args()

    from app.examples.bundled import example_definition, example_wing
    from app.examples.lattice import lattice_model
    from app.numerics.fm import direct_modes
    from app.services.queries import load_reduced
    from app.services.tenants import create_key, create_tenant

    rows = []
    with deployment() as (ctx, env):
        tid = create_tenant(ctx, "bench")
        _kid, key = create_key(ctx, tid)
        wing = example_wing()
        wing_id, t_wing = _build(ctx, tid, wing.K, wing.M, np.asarray(wing.dof_labels), lambda sid: example_definition(sid, wing))
        lat = lattice_model(args.dof)
        i, j = lat.spring_dofs
        big_def = lambda sid: {  # noqa: E731
            "structure_id": sid, "n_modes": args.n_modes,
            "fictitious_masses": [{"sites": [{"dof": int(i)}], "value": 0.02}],
            "variations": [{"name": "k", "kind": "spring", "sites": [{"dof": int(i)}, {"dof": int(j)}], "nominal": float(lat.spring_stiffness)}],
        }
        big_id, t_big = _build(ctx, tid, lat.K, lat.M, None, big_def)

        batch_rows = []
        with server(env) as base, httpx.Client(base_url=base, headers={"X-API-Key": key}, timeout=60) as c:
            rng = np.random.default_rng(0)
            for mid, name, nominal, label in ((wing_id, "k_theta", wing.k_theta, "wing (73 DOF, n_f=14)"),
                                               (big_id, "k", lat.spring_stiffness, f"plate ({lat.n} DOF, n_f={args.n_modes})")):
                url = f"/v1/models/{mid}/frequencies"
                bodies = [{"variation": {name: float(nominal * v)}} for v in rng.uniform(0.03, 21.0, args.requests)]
                _latencies(c, url, bodies[:100])  # warm the cache and the connection
                lat_s = _latencies(c, url, bodies)
                q = np.quantile(lat_s, [0.5, 0.99]) * 1e3
                clients = [httpx.Client(base_url=base, headers={"X-API-Key": key}, timeout=60) for _ in range(4)]
                chunks = [bodies[w::4] for w in range(4)]
                t0 = time.perf_counter()
                with ThreadPoolExecutor(4) as pool:
                    list(pool.map(lambda w: _latencies(clients[w], url, chunks[w]), range(4)))
                conc = len(bodies) / (time.perf_counter() - t0)
                for cl in clients:
                    cl.close()
                batch = {"batch": {name: (nominal * np.geomspace(0.03, 21.0, 10_000)).tolist()}}
                bt = _batch_times(c, url, ctx, tid, mid, batch, args.batch_repeats)
                rows.append([label, f"{q[0]:.2f}", f"{q[1]:.2f}", f"{1 / statistics.mean(lat_s):.0f}", f"{conc:.0f}",
                             f"{bt['http']:.3f}", f"{bt['http'] / bt['eig']:.1f}"])
                batch_rows.append([label, f"{bt['http']:.3f}", f"{bt['num']:.3f}", f"{bt['eig']:.3f}",
                                   f"{bt['http'] / bt['eig']:.2f}", f"{bt['num'] / bt['eig']:.2f}",
                                   f"{bt['server_cpu']:.3f}", f"{bt['eig_cpu']:.3f}", f"{bt['server_cpu'] / bt['eig_cpu']:.2f}"])

            # direct full-order re-analysis of one variation vs the FM answer
            entry = load_reduced(ctx, tid, big_id)
            vals = np.array([[0.05 * lat.spring_stiffness]])
            t0 = time.perf_counter()
            for _ in range(200):
                entry.solve(vals)
            t_fm_numeric = (time.perf_counter() - t0) / 200
            url = f"/v1/models/{big_id}/frequencies"
            t_fm_http = float(np.median(_latencies(c, url, [{"variation": {"k": float(vals[0, 0])}}] * 200)))
            from app.numerics.variations import assemble_variation, spring_family

            fam = spring_family("k", lat.n, i, j, nominal=lat.spring_stiffness)
            dK, dM = assemble_variation([fam], {"k": float(vals[0, 0])}, lat.n)
            t0 = time.perf_counter()
            direct_modes(lat.K + dK, lat.M + dM, args.n_modes // 2)
            t_direct = time.perf_counter() - t0

    print(table("Frequency queries over HTTP (warm, sequential; concurrency 4 for req/s conc.)",
                ["model", "p50 ms", "p99 ms", "req/s", "req/s conc.", "10^4 batch s", "batch/eigh"], rows))
    print()
    print(table("Direct full-order re-analysis vs FM query (same variation, same run)",
                ["model", "build s", "direct s", "FM numerics ms", "FM HTTP ms", "direct/FM(HTTP)", "direct/FM(numerics)"],
                [[f"plate {lat.n} DOF", f"{t_big:.2f}", f"{t_direct:.2f}", f"{t_fm_numeric * 1e3:.3f}", f"{t_fm_http * 1e3:.2f}",
                  f"{t_direct / t_fm_http:.0f}x", f"{t_direct / t_fm_numeric:.0f}x"],
                 [f"wing {wing.n_dof} DOF", f"{t_wing:.2f}", "", "", "", "", ""]]))
    print()
    print(table("10^4-case frequency batch (target <= 1 s over HTTP): HTTP against the numerics alone and one stacked eigh "
                f"(same run, fastest of {args.batch_repeats})",
                ["model", "HTTP s", "numerics s", "stacked eigh s", "HTTP/eigh", "numerics/eigh",
                 "server CPU s", "eigh CPU s", "server CPU/eigh CPU"], batch_rows))


if __name__ == "__main__":
    main()
