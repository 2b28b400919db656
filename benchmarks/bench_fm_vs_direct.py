"""FM flutter query against the direct full-order route on a shell wing box of 10^4 or 10^5 DOFs.

    python benchmarks/bench_fm_vs_direct.py [--size 100000] [--variations 5] [--reps 20] [--n-modes 14]

The model is the cantilevered shell wing box of :mod:`app.examples.wingbox`
(skins, spars, ribs, a tip store on a pitch spring ``k_theta``) with
Theodorsen strips on the ribs' corner DOFs (a few dozen of its DOFs).  It is
uploaded and built in a temporary embedded deployment exactly as the service
does (structure, physical GAF table, FM build job), then for a few spring
variations:

* FM: the service's flutter query (Eq. 14 on the basic system's RFA),
  in-process through ``app.services.stability.flutter`` and over HTTP
  (uvicorn on loopback), median over ``--reps`` calls per variation;
* direct: what the FM model avoids for each new variation - new modes of the
  actual ``K + Delta K, M`` (the project's factorization backend, as many
  modes as the FM model keeps), projection of the physical GAFs on them
  (Eq. 12), a new RFA with the model's settings (Eq. 13) and the same
  state-space flutter search, timed once per variation.

Printed: the build time, both times per variation, the ratio direct/FM, the
FM-vs-direct difference of ``q_F`` and ``omega_F``, and the FM query in
eigvals-equivalents (its time over one ``numpy.linalg.eigvals`` of its own
Eq. 14 state matrix, measured in the same run).  ``--json PATH`` also
writes the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import httpx
import numpy as np

from _server import deployment, eigvals_ms, server, table  # noqa: I001

#: The swept spring range, as fractions of the nominal ``k_theta``.
FACTORS = (0.1, 2.0)
RFA = {"method": "minimum_state", "n_lags": 8}
FLIGHT = {"condition": "matched", "density": 1.225, "V_range": [60.0, 400.0]}


def k_table() -> np.ndarray:
    """The bundled example's 14 reduced frequencies (0-1.5) and three more up to 3 for the low speeds."""
    from app.examples.wing_aero import default_k_table

    return np.concatenate([default_k_table(), [2.0, 2.5, 3.0]])


def definition(structure_id: str, aero_id: str, box, n_modes: int, rfa: dict) -> dict:  # noqa: ANN001
    wing_end, store_end = box.spring_dofs
    return {
        "structure_id": structure_id, "name": f"wing box {box.n} DOF", "n_modes": n_modes,
        "fictitious_masses": [{"sites": [{"dof": int(box.fictitious_dof)}],
                               "value": 2.0 * float(box.properties["store_inertia"])}],
        "variations": [{"name": "k_theta", "kind": "spring", "sites": [{"dof": int(wing_end)}, {"dof": int(store_end)}],
                        "nominal": float(box.k_theta), "units": "N*m/rad",
                        # modes at the soft end of the swept range (the service's rule for a declared range)
                        "range": [float(FACTORS[0] * box.k_theta), float(FACTORS[1] * box.k_theta)]}],
        "damping": 0.01,
        "aero": {"dataset_id": aero_id, "rfa": rfa},
    }


def first_flutter(crossings) -> tuple[float, float]:  # noqa: ANN001
    for c in crossings:
        if c.kind == "flutter" and c.direction == "destabilizing":
            return float(c.q), float(c.omega)
    return float("nan"), float("nan")


def direct_route(box, defn, k, Q, value: float) -> dict:  # noqa: ANN001
    """Modes of the actual structure + Eq. 12 projection + Eq. 13 fit + state-space flutter, each timed."""
    from app.numerics.aeroelastic import fit_basic_aero, project_gaf
    from app.numerics.fm import direct_modes
    from app.numerics.stability import flutter_search
    from app.numerics.statespace import AeroelasticSystem
    from app.numerics.variations import assemble_variation, spring_family
    from app.schemas.stability import Flight
    from app.services.models import _rfa_kwargs
    from app.services.stability import _flight_kwargs

    fam = spring_family("k_theta", box.n, *box.spring_dofs, nominal=box.k_theta)
    dK, dM = assemble_variation([fam], {"k_theta": value}, box.n)
    t = [time.perf_counter()]
    modes = direct_modes(box.K + dK, box.M + dM, defn.n_modes, backend=defn.backend)
    om, phi = np.asarray(modes.omega_f), np.asarray(modes.phi_f)
    t.append(time.perf_counter())
    Q_d = project_gaf(phi[box.aero_dofs], Q, len(box.aero_dofs))
    t.append(time.perf_counter())
    zeta = float(defn.damping)
    aero = fit_basic_aero(k, Q_d, b=box.semichord, mach=0.0, omega_b=om, zeta=zeta, **_rfa_kwargs(defn))
    t.append(time.perf_counter())
    n = om.size
    system = AeroelasticSystem.from_rfa(np.eye(n), np.diag(2.0 * zeta * om), np.diag(om**2), aero.rfa, aero.b,
                                        k_range=aero.k_range)
    res = flutter_search(system, q_rtol=1e-6, **_flight_kwargs(Flight.model_validate(FLIGHT)))
    t.append(time.perf_counter())
    q, w = first_flutter(res.crossings)
    d = np.diff(t)
    return {"modes_s": d[0], "projection_s": d[1], "rfa_s": d[2], "flutter_s": d[3], "total_s": t[-1] - t[0],
            "q": q, "omega": w, "backend": modes.backend}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=100_000, help="nominal DOF count: 10000 (quick) or 100000")
    ap.add_argument("--variations", type=int, default=5, help="spring variations (k_theta 10 %% ... 200 %% of nominal)")
    ap.add_argument("--reps", type=int, default=20, help="FM queries timed per variation")
    ap.add_argument("--n-modes", type=int, default=14, help="modes of the FM model and of the direct route")
    ap.add_argument("--rfa", choices=("minimum_state", "roger"), default="minimum_state",
                    help="RFA of the model and of the direct route (8 lags, or Roger's 3 lag roots)")
    ap.add_argument("--no-http", action="store_true", help="time the in-process query path only")
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = ap.parse_args()

    from app.examples.wingbox import wing_box_model
    from app.schemas.models import ModelCreate
    from app.schemas.stability import FlutterQuery
    from app.services import stability as st
    from app.services.aero import store_aero
    from app.services.models import create_model
    from app.services.queries import load_reduced, values_matrix
    from app.services.structures import store_structure
    from app.services.tenants import create_key, create_tenant
    from app.numerics.statespace import FlightConditions
    from worker.loop import run_once

    load0 = os.getloadavg()[0]
    rfa = RFA if args.rfa == "minimum_state" else {"method": "roger", "lag_roots": [-0.02, -0.1, -0.5]}
    t0 = time.perf_counter()
    box = wing_box_model(args.size)
    t_mesh = time.perf_counter() - t0
    k = k_table()
    Q = box.strip_gaf(k)
    factors = np.geomspace(*FACTORS, args.variations) if args.variations > 1 else np.array([0.5])
    values = box.k_theta * factors
    fm: list[dict] = []
    with deployment() as (ctx, env):
        tid = create_tenant(ctx, "bench")
        _kid, key = create_key(ctx, tid)
        s = store_structure(ctx, tid, box.K, box.M, labels=box.labels, coordinates=box.grid_coordinates,
                            units={"length": "m", "mass": "kg", "time": "s"})
        aero, _ = store_aero(ctx, tid, k=k, Q=Q, mach=0.0, semichord=box.semichord, convention="eq14",
                             basis="physical", dofs=[int(d) for d in box.aero_dofs],
                             units={"length": "m", "mass": "kg", "time": "s", "dynamic_pressure": "Pa"},
                             name="strip theory on the rib corners")
        defn = ModelCreate.model_validate(definition(s.row.id, aero.id, box, args.n_modes, rfa))
        model, _, _ = create_model(ctx, tid, defn)
        t0 = time.perf_counter()
        assert run_once(ctx) == "succeeded"
        t_build = time.perf_counter() - t0
        mid = model.id

        entry = load_reduced(ctx, tid, mid)
        for v in values:
            body = {"variation": {"k_theta": float(v)}, "flight": FLIGHT}
            q = FlutterQuery.model_validate(body)
            out = st.flutter(ctx, tid, mid, q)  # warm
            ts = []
            for _ in range(args.reps):
                t = time.perf_counter()
                st.flutter(ctx, tid, mid, FlutterQuery.model_validate(body))
                ts.append(time.perf_counter() - t)
            q_ne = FlutterQuery.model_validate({**body, "estimates": False})
            ts_ne = []
            for _ in range(args.reps):
                t = time.perf_counter()
                st.flutter(ctx, tid, mid, q_ne)
                ts_ne.append(time.perf_counter() - t)
            f = out["flutter"] or {}
            A = st._system(entry, values_matrix(entry, variation={"k_theta": float(v)}), "GB_ba").state_matrices(
                FlightConditions.matched_from_V([0.5 * sum(FLIGHT["V_range"])], FLIGHT["density"]))[0]
            fm.append({"value": float(v), "inproc_s": float(np.median(ts)), "inproc_noest_s": float(np.median(ts_ne)),
                       "q": f.get("dynamic_pressure", float("nan")), "omega": f.get("omega_rad_s", float("nan")),
                       "n_states": int(A.shape[0]), "eig_ms": eigvals_ms(A)})
        if not args.no_http:
            with server(env) as base, httpx.Client(base_url=base, headers={"X-API-Key": key}, timeout=600) as c:
                url = f"/v1/models/{mid}/flutter"
                for rec in fm:
                    body = {"variation": {"k_theta": rec["value"]}, "flight": FLIGHT}
                    c.post(url, json=body).raise_for_status()  # loads the model into the server's cache
                    ts = []
                    for _ in range(args.reps):
                        t = time.perf_counter()
                        r = c.post(url, json=body)
                        ts.append(time.perf_counter() - t)
                        r.raise_for_status()
                    rec["http_s"] = float(np.median(ts))
                    assert abs(r.json()["flutter"]["dynamic_pressure"] / rec["q"] - 1) < 1e-9
        direct = [direct_route(box, defn, k, Q, float(v)) for v in values]

    rows = []
    for rec, d in zip(fm, direct):
        ref = rec.get("http_s", rec["inproc_s"])
        rows.append([f"{rec['value'] / box.k_theta:.3f}", f"{rec['inproc_s'] * 1e3:.2f}",
                     f"{rec['http_s'] * 1e3:.2f}" if "http_s" in rec else "-",
                     f"{d['modes_s']:.2f}", f"{d['projection_s'] * 1e3:.1f}", f"{d['rfa_s']:.2f}",
                     f"{d['flutter_s'] * 1e3:.0f}", f"{d['total_s']:.2f}", f"{d['total_s'] / ref:.0f}x",
                     f"{rec['q']:.1f}", f"{d['q']:.1f}", f"{rec['q'] / d['q'] - 1:+.2e}",
                     f"{rec['omega'] / d['omega'] - 1:+.2e}"])
    fm_in = float(np.median([r["inproc_s"] for r in fm]))
    fm_ne = float(np.median([r["inproc_noest_s"] for r in fm]))
    fm_http = float(np.median([r["http_s"] for r in fm])) if not args.no_http else None
    t_dir = float(np.median([d["total_s"] for d in direct]))
    eig = float(np.median([r["eig_ms"] for r in fm])) / 1e3
    dq = max(abs(r["q"] / d["q"] - 1) for r, d in zip(fm, direct))
    dw = max(abs(r["omega"] / d["omega"] - 1) for r, d in zip(fm, direct))
    b_ = box.sizes
    print(f"wing box: {box.n} DOF (n_c, n_h, n_s, rib_every = {b_}), {box.n_ribs} ribs, aero on {len(box.aero_dofs)} "
          f"DOFs; FM model {args.n_modes} modes + {rfa['method']} RFA, {fm[0]['n_states']} states; "
          f"direct factorization backend {direct[0]['backend']}")
    print(table("FM flutter query vs the direct route, per variation (FM: median of "
                f"{args.reps}; direct: once; q in Pa)",
                ["k_theta/nom", "FM in-proc ms", "FM HTTP ms", "modes s", "proj ms", "RFA s", "flutter ms",
                 "direct s", "direct/FM", "q_F FM", "q_F direct", "dq/q", "domega/omega"], rows))
    print()
    summary = [["mesh generation s", f"{t_mesh:.2f}"], ["FM build (once) s", f"{t_build:.2f}"],
               ["FM query in-process, median ms", f"{fm_in * 1e3:.2f}"],
               ["FM query in-process without estimates, median ms", f"{fm_ne * 1e3:.2f}"]]
    if fm_http is not None:
        summary.append(["FM query over HTTP, median ms", f"{fm_http * 1e3:.2f}"])
    ref = fm_http if fm_http is not None else fm_in
    summary += [["direct route per variation, median s", f"{t_dir:.2f}"],
                ["direct / FM (HTTP)" if fm_http is not None else "direct / FM (in-process)", f"{t_dir / ref:.0f}x"],
                ["direct / FM (in-process)", f"{t_dir / fm_in:.0f}x"],
                ["build + 1 query / direct: break-even variations", f"{t_build / t_dir:.1f}"],
                [f"one eigvals ({fm[0]['n_states']} x {fm[0]['n_states']}) ms", f"{eig * 1e3:.3f}"],
                ["FM query in eigvals-equivalents (HTTP / in-process)" if fm_http is not None
                 else "FM query in eigvals-equivalents (in-process)",
                 (f"{fm_http / eig:.0f} / " if fm_http is not None else "") + f"{fm_in / eig:.0f}"],
                ["max |dq_F|/q_F, max |domega_F|/omega_F (FM vs direct)", f"{dq:.2e}, {dw:.2e}"]]
    summary.append(["load average (1 min) at start / end (the machine may be shared)",
                    f"{load0:.1f} / {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"])
    print(table("Summary (same run)", ["quantity", "value"], summary))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"n_dof": box.n, "build_s": t_build, "fm": fm, "direct": direct, "max_dq": dq, "max_domega": dw,
                       "fm_inproc_s": fm_in, "fm_http_s": fm_http, "direct_s": t_dir, "eig_s": eig}, fh, indent=1)


if __name__ == "__main__":
    main()
