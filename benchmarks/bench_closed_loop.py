"""Closed-loop flutter over HTTP: 14 modes + 8 lag states + 12 actuator states, and a closed-loop sweep.

    python benchmarks/bench_closed_loop.py [--requests 30] [--sweep 1000]

The example wing gets four trailing-edge flap segments (strip theory with
Theodorsen's flap terms), each driven by a third-order actuator, and a tip
pitch-rate sensor feeding all four (a zero-order law, as in the paper).  The
basic system is fitted with an 8-lag Minimum-State approximation.

Each closed-loop row is compared with the open-loop one on the same model in
the same run (``closed / open``): the flutter query's p50 latency, and the
sweep job of the same variations.
"""

from __future__ import annotations

import argparse
import time

import httpx
import numpy as np

from _server import deployment, eigvals_ms, model_state_matrix, server, table  # noqa: I001

FLIGHT = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=30)
    ap.add_argument("--sweep", type=int, default=1000)
    args = ap.parse_args()

    from app.examples.bundled import example_aero, example_definition, example_wing
    from app.examples.wing_control import default_actuator, tip_pitch_rate_sensor, wing_control_gaf
    from app.schemas.models import ModelCreate
    from app.services.aero import store_aero
    from app.services.models import create_model
    from app.services.structures import store_structure
    from app.services.tenants import create_key, create_tenant
    from worker.loop import run_once

    wing = example_wing()
    ex = example_aero(wing)
    L = float(wing.y[-1])
    spans = [(L * (0.6 + 0.1 * i), L * (0.7 + 0.1 * i)) for i in range(4)]
    Qc = np.concatenate([wing_control_gaf(wing, ex["k"], span=s) for s in spans], axis=2)
    ex["Q"] = np.concatenate([ex["Q"], Qc], axis=2)
    act = default_actuator()
    dof, _sensor = tip_pitch_rate_sensor(wing)
    with deployment() as (ctx, env):
        tid = create_tenant(ctx, "bench")
        _kid, key = create_key(ctx, tid)
        st = store_structure(ctx, tid, wing.K, wing.M, labels=np.asarray(wing.dof_labels))
        aero, _ = store_aero(ctx, tid, **{**ex, "n_control": 4})
        defn = example_definition(st.row.id, wing, aero.id)
        defn["aero"]["rfa"] = {"method": "minimum_state", "n_lags": 8}
        defn["control"] = {
            "surfaces": [None] * 4,
            "actuators": [{"num": np.asarray(act.num).tolist(), "den": np.asarray(act.den).tolist()}] * 4,
            "sensors": [{"name": "tip_pitch_rate", "sites": [{"dof": int(dof)}], "kind": "velocity"}],
            "law": {"gain": [[0.005]] * 4},
        }
        model, _, _ = create_model(ctx, tid, ModelCreate.model_validate(defn))
        assert run_once(ctx) == "succeeded"
        mid = model.id
        t_eig = eigvals_ms(model_state_matrix(ctx, tid, mid, FLIGHT))
        rows = []
        with server(env) as base, httpx.Client(base_url=base, headers={"X-API-Key": key}, timeout=3600) as c:
            url = f"/v1/models/{mid}/flutter"
            ks = wing.k_theta * np.random.default_rng(2).uniform(0.03, 21.0, args.requests)
            p50 = {}
            for loop in ("open", "closed"):
                c.post(url, json={"flight": FLIGHT, "loop": loop}).raise_for_status()
                lat = []
                for k in ks:
                    t = time.perf_counter()
                    c.post(url, json={"variation": {"k_theta": float(k)}, "flight": FLIGHT, "loop": loop}).raise_for_status()
                    lat.append(time.perf_counter() - t)
                q = np.quantile(lat, [0.5, 0.99]) * 1e3
                p50[loop] = q[0]
                ratio = "" if loop == "open" else f"{p50['closed'] / p50['open']:.2f}"
                rows.append([f"flutter ({loop} loop)", args.requests, f"{q[0]:.1f}", f"{q[1]:.1f}", ratio,
                             f"{q[0] / t_eig:.0f}"])
            grid = (wing.k_theta * np.geomspace(0.03, 21.0, args.sweep)).tolist()
            job = {}
            for loop in ("open", "closed"):
                c.post(f"/v1/models/{mid}/sweep-jobs", json={"parameters": {"k_theta": grid}, "frequencies": False,
                                                             "flutter": {"flight": FLIGHT, "loop": loop}}).raise_for_status()
                t = time.perf_counter()
                assert run_once(ctx) == "succeeded"
                job[loop] = time.perf_counter() - t
                ratio = "" if loop == "open" else f"{job['closed'] / job['open']:.2f}"
                rows.append([f"{loop}-loop sweep of {args.sweep} variations (job)", 1, f"{job[loop] * 1e3:.0f}", "",
                             ratio, f"{job[loop] * 1e3 / args.sweep / t_eig:.1f}"])
    print(table("Closed-loop queries over HTTP (example wing: 14 modes + 8 MS lags + 4 x 3rd-order actuators; "
                f"one eigvals of the open loop's 36-state Eq. 14 matrix = {t_eig:.3f} ms)",
                ["query", "n", "p50 ms", "p99 ms", "closed / open", "eigvals-equivalents (sweep: per variation)"], rows))


if __name__ == "__main__":
    main()
