"""Stability queries over HTTP, warm: flutter p50/p99, root locus, sweeps, p-k vs state space,
and the FM query against the direct full-order route.

The flutter query is also timed as a service call in this process (no HTTP, no JSON), beside the
HTTP floor of its route (a request refused with 422 before any search), so the two costs show apart.

    python benchmarks/bench_stability.py [--requests 200]

The example wing+store model (14 FM modes + 8 Minimum-State lag states) is
built in a temporary embedded deployment; uvicorn serves it on loopback.
The direct route for one variation is what the FM model avoids: new modes
of the full FE model, projection of the physical aerodynamics onto them, a
new rational fit, and the flutter search.
"""

from __future__ import annotations

import argparse
import time

import httpx
import numpy as np
from threadpoolctl import threadpool_limits

from _server import deployment, eigvals_ms, model_state_matrix, server, table  # noqa: I001

FLIGHT = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=200)
    ap.add_argument("--sweep", type=int, default=1000)
    ap.add_argument("--sweep-repeat", type=int, default=3, help="Runs of the sweep job (the best is shown).")
    args = ap.parse_args()

    from app.examples.bundled import example_aero, example_definition, example_wing
    from app.schemas.models import ModelCreate
    from app.services.aero import store_aero
    from app.services.models import create_model
    from app.services.structures import store_structure
    from app.services.tenants import create_key, create_tenant
    from worker.loop import run_once

    wing = example_wing()
    with deployment() as (ctx, env):
        tid = create_tenant(ctx, "bench")
        _kid, key = create_key(ctx, tid)
        st = store_structure(ctx, tid, wing.K, wing.M, labels=np.asarray(wing.dof_labels))
        aero, _ = store_aero(ctx, tid, **example_aero(wing))
        # The benchmark case: 14 modes + 8 Minimum-State lag states (the bundled
        # example itself fits Roger's 42 states for accuracy on strip theory).
        defn = example_definition(st.row.id, wing, aero.id)
        defn["aero"]["rfa"] = {"method": "minimum_state", "n_lags": 8}
        model, _, _ = create_model(ctx, tid, ModelCreate.model_validate(defn))
        t0 = time.perf_counter()
        assert run_once(ctx) == "succeeded"
        t_build = time.perf_counter() - t0
        mid = model.id
        A = model_state_matrix(ctx, tid, mid, FLIGHT)
        # The bundled example as shipped (Roger's fit, each lag root once per mode).
        roger, _, _ = create_model(ctx, tid, ModelCreate.model_validate(example_definition(st.row.id, wing, aero.id)))
        assert run_once(ctx) == "succeeded"
        A_roger = model_state_matrix(ctx, tid, roger.id, FLIGHT)
        rows = []
        with server(env) as base, httpx.Client(base_url=base, headers={"X-API-Key": key}, timeout=600) as c:
            rng = np.random.default_rng(1)
            ks = wing.k_theta * rng.uniform(0.03, 21.0, args.requests)

            def timed(url, body):  # noqa: ANN001, ANN202
                t = time.perf_counter()
                r = c.post(url, json=body)
                dt = time.perf_counter() - t
                r.raise_for_status()
                return dt, r

            for method in ("state_space", "pk"):
                url = f"/v1/models/{mid}/flutter"
                n = args.requests if method == "state_space" else max(10, args.requests // 10)
                timed(url, {"variation": {"k_theta": float(ks[0])}, "flight": FLIGHT, "method": method})
                lat = [timed(url, {"variation": {"k_theta": float(k)}, "flight": FLIGHT, "method": method})[0] for k in ks[:n]]
                q = np.quantile(lat, [0.5, 0.99]) * 1e3
                rows.append([f"flutter ({method})", n, f"{q[0]:.1f}", f"{q[1]:.1f}", q[0]])
            # What the HTTP layer and the search cost apart: the same queries through the service
            # call in this process (no HTTP, no JSON), and the round trip of a request that computes nothing.
            from app.schemas.stability import FlutterQuery
            from app.services.stability import flutter as flutter_call

            fq = [FlutterQuery.model_validate({"variation": {"k_theta": float(k)}, "flight": FLIGHT}) for k in ks]
            flutter_call(ctx, tid, mid, fq[0])
            with threadpool_limits(1):
                lat = []
                for body in fq:
                    t = time.perf_counter()
                    flutter_call(ctx, tid, mid, body)
                    lat.append(time.perf_counter() - t)
            q = np.quantile(lat, [0.5, 0.99]) * 1e3
            rows.append(["flutter (state_space), service call in process", len(fq), f"{q[0]:.1f}", f"{q[1]:.1f}", q[0]])
            lat = []
            for _ in range(args.requests):
                t = time.perf_counter()
                r = c.post(f"/v1/models/{mid}/flutter", json={"flight": FLIGHT, "q_rtol": -1.0})
                lat.append(time.perf_counter() - t)
                assert r.status_code == 422
            q = np.quantile(lat, [0.5, 0.99]) * 1e3
            rows.append(["HTTP floor: the same route refused (422 on q_rtol; key, body, no search)", args.requests,
                         f"{q[0]:.1f}", f"{q[1]:.1f}", q[0]])
            url = f"/v1/models/{roger.id}/flutter"
            n = max(10, args.requests // 4)
            timed(url, {"variation": {"k_theta": float(ks[0])}, "flight": FLIGHT})
            lat = [timed(url, {"variation": {"k_theta": float(k)}, "flight": FLIGHT})[0] for k in ks[:n]]
            q = np.quantile(lat, [0.5, 0.99]) * 1e3
            rows.append([f"flutter, bundled example as shipped (Roger, {A_roger.shape[0]} states)", n, f"{q[0]:.1f}",
                         f"{q[1]:.1f}", f"{q[0] / eigvals_ms(A_roger):.0f} (of its own {A_roger.shape[0]} x "
                         f"{A_roger.shape[0]} eigvals)"])
            rl = [timed(f"/v1/models/{mid}/root-locus", {"flight": {**FLIGHT, "n_points": 200}})[0] for _ in range(10)]
            rows.append(["root locus (200 q points)", 10, f"{np.median(rl) * 1e3:.1f}", f"{np.max(rl) * 1e3:.1f}",
                         np.median(rl) * 1e3])
            grid = (wing.k_theta * np.geomspace(0.03, 21.0, args.sweep)).tolist()
            # The sweep job on one thread (one sweep thread, one BLAS thread), against one eigvals of
            # the model's state size in the same run.
            ctx.settings.sweep_threads = 1
            with threadpool_limits(1):
                t_sweep = []
                for _ in range(args.sweep_repeat):
                    dt, _ = timed(f"/v1/models/{mid}/sweep-jobs",
                                  {"parameters": {"k_theta": grid}, "frequencies": False, "flutter": {"flight": FLIGHT}})
                    t = time.perf_counter()
                    assert run_once(ctx) == "succeeded"
                    t_sweep.append(time.perf_counter() - t)
                t_sweep = min(t_sweep)
                t_eig_s = eigvals_ms(A) / 1e3
            rows.append([f"sweep of {args.sweep} variations (job, 1 thread)", 1, f"{t_sweep * 1e3:.0f}", "",
                         t_sweep * 1e3 / args.sweep])
            per_var = [[args.sweep, f"{t_sweep / args.sweep * 1e3:.3f}", f"{t_eig_s * 1e3:.3f}",
                        f"{t_sweep / args.sweep / t_eig_s:.1f}"]]
            p50_fm = float(rows[0][2]) / 1e3
        t_eig = eigvals_ms(A)
        for r in rows:
            r[-1] = r[-1] if isinstance(r[-1], str) else f"{r[-1] / t_eig:.0f}"

        t_direct = direct_route(wing, float(ks[0]))
    print(table(f"Stability queries over HTTP (warm; example wing, 14 modes + 8 lag states; one eigvals of its "
                f"{A.shape[0]} x {A.shape[0]} Eq. 14 matrix = {t_eig:.3f} ms)",
                ["query", "n", "p50 ms", "p99 / max ms", "eigvals-equivalents (p50; sweep: per variation)"], rows))
    print()
    print(table("Sweep job per variation, one thread, against one numpy.linalg.eigvals of the state size",
                ["variations", "ms / variation", "eigvals ms", "eigvals-equivalents / variation"], per_var))
    print()
    print(table("FM query vs the direct full-order route for one variation",
                ["model build s", "direct route s", "FM flutter p50 ms", "speed-up"],
                [[f"{t_build:.2f}", f"{t_direct:.2f}", f"{p50_fm * 1e3:.1f}", f"{t_direct / p50_fm:.0f}x"]]))


def direct_route(wing, k_theta: float) -> float:  # noqa: ANN001
    """New modes of the actual FE model + projection + RFA + flutter search, timed."""
    from app.examples.bundled import example_aero
    from app.numerics.aeroelastic import fit_basic_aero, project_gaf
    from app.numerics.fm import direct_modes
    from app.numerics.stability import flutter_search
    from app.numerics.statespace import AeroelasticSystem

    ex = example_aero(wing)
    t = time.perf_counter()
    modes = direct_modes(wing.stiffness(k_theta), wing.M, 13)
    phi, om = np.asarray(modes.phi_f), np.asarray(modes.omega_f)
    Q = project_gaf(phi, ex["Q"], wing.n_dof)
    aero = fit_basic_aero(ex["k"], Q, b=ex["semichord"], mach=0.0, omega_b=om, zeta=0.01, n_lags=8)
    n = om.size
    system = AeroelasticSystem.from_rfa(np.eye(n), np.diag(0.02 * om), np.diag(om**2), aero.rfa, aero.b, k_range=aero.k_range)
    flutter_search(system, condition="matched", rho=1.225, V_range=(1.0, 110.0), n_points=61)
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
