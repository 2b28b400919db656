"""Coupled/decoupled store study through the Fictus client (Karpel & Wieseman 1994).

The paper's numerical example varies the pitch stiffness ``k_theta`` of a tip
store's decoupling mechanism: coupled (nominal) and decoupled (-96.5 %), and
shows that one fictitious-mass model covers -95 % .. +2000 % with accurate
frequencies (Table 2, Eq. 23) and flutter (Tables 3-4, Eq. 14).  This script
repeats the study end to end against a running service, using only
:class:`app.client.FictusClient` on the bundled example model (the wing with a
tip store on a pitch spring that ``./scripts/serve`` loads):

* natural frequencies and state-space flutter (matched sea-level flight,
  ρ = 1.225 kg/m³, V = 1..110 m/s) for ``k_theta`` from 3 % to 2100 % of
  nominal, in one sweep request;
* a full-order validation of the coupled and decoupled frequencies
  (the service solves Eq. 4 directly and reports the FM error per mode);
* coupled vs decoupled flutter from the Eq. 14 state-space model and from p-k
  on the tabulated GAFs (the comparison of the paper's Table 3);
* PNG plots downloaded from the service's plot endpoints: frequencies and
  the flutter boundary vs ``k_theta``, coupled and decoupled root loci and
  V-g plots, and the Eq. 13 fit of two GAF terms.

Usage::

    export FICTUS_URL=http://127.0.0.1:8000 FICTUS_API_KEY=fx_...
    python examples/store_study_client.py --out store_study [--model md_...]

It prints the tables and writes them (``store_study.csv``, ``coupling.csv``)
next to the plots.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.client import FictusClient, FictusError, Model, matched  # noqa: E402
from app.cli.output import table  # noqa: E402

PARAM = "k_theta"
EXAMPLE_PREFIX = "example: wing + tip store"
DECOUPLED_FRACTION = 0.035  # the paper's decoupling mechanism: k_theta reduced by 96.5 %
RHO = 1.225  # kg/m^3, sea level
V_RANGE = (1.0, 110.0)  # m/s
TABLE_PERCENT = [3, 3.5, 5, 10, 20, 40, 60, 100, 180, 300, 600, 1000, 1500, 2100]
N_FREQ = 5  # modes shown per case


def find_example(fx: FictusClient, model_id: str | None) -> Model:
    """The requested model, or the bundled example (waiting for its build)."""
    if model_id is None:
        found = [m for m in fx.list_models() if (m.name or "").startswith(EXAMPLE_PREFIX)]
        if not found:
            raise SystemExit("no example model on this service; start it with ./scripts/serve or pass --model")
        model_id = found[-1].id
    model = fx.wait_for_model(model_id, timeout=300)
    if PARAM not in model.parameters:
        raise SystemExit(f"model {model_id} has no '{PARAM}' variation (it has {model.parameters})")
    return model


def nominal_of(model: Model) -> float:
    return float(next(v["nominal"] for v in model.definition["variations"] if v["name"] == PARAM))


def study_table(fx: FictusClient, model: Model, nominal: float, flight: dict) -> tuple[list[str], list[list]]:
    """Frequencies and flutter per k_theta (% of nominal), one sweep request."""
    k = [p / 100.0 * nominal for p in TABLE_PERCENT]
    sw = fx.sweep(model.id, {PARAM: k}, flutter=flight, n_modes=N_FREQ)
    heads = ["k_theta %", "k_theta", *[f"f{i + 1} Hz" for i in range(N_FREQ)], "q_F", "V_F", "f_F Hz", "mode", "q_D"]
    rows = []
    for i, pct in enumerate(TABLE_PERCENT):
        qf = sw.flutter_dynamic_pressure[i]
        vf = np.sqrt(2 * qf / RHO) if np.isfinite(qf) else np.nan
        mode = int(sw.flutter_mode[i])
        rows.append([pct, k[i], *sw.frequency_hz[i, :N_FREQ].tolist(), qf, vf, sw.flutter_frequency_hz[i],
                     mode if mode >= 0 else None, sw.divergence_dynamic_pressure[i]])
    return heads, rows


def coupling_table(fx: FictusClient, model: Model, nominal: float, flight: dict) -> tuple[list[str], list[list]]:
    """Coupled vs decoupled: FM frequency error against the direct solution, and flutter by two methods."""
    heads = ["case", "k_theta", "max FM error % (7 modes)", "q_F state-space", "f_F Hz", "q_F p-k", "f_F Hz (p-k)",
             "q_F diff %"]
    rows = []
    for label, value in (("coupled", nominal), ("decoupled", DECOUPLED_FRACTION * nominal)):
        case = {PARAM: value}
        job = fx.validate(model.id, case, n_modes=7, timeout=120)
        err = max(abs(m["error_percent"]) for m in job.result["modes"])
        ss = fx.flutter(model.id, case, flight).flutter
        pk = _pk_flutter(fx, model, case, flight, label)
        q_ss = ss.dynamic_pressure if ss else np.nan
        q_pk = pk.dynamic_pressure if pk else np.nan
        rows.append([label, value, err, q_ss, ss.frequency_hz if ss else None, q_pk, pk.frequency_hz if pk else None,
                     100.0 * (q_ss / q_pk - 1.0)])
    return heads, rows


def _pk_flutter(fx: FictusClient, model: Model, case: dict, flight: dict, label: str):  # noqa: ANN202
    """p-k flutter; a bracketing failure on the default velocity grid is retried on a finer one."""
    try:
        return fx.flutter(model.id, case, flight, method="pk").flutter
    except FictusError as exc:
        if exc.field != "flight":
            raise
        print(f"note: p-k on the default grid failed for the {label} case ({exc.detail}); retrying with 200 points",
              file=sys.stderr)
        return fx.flutter(model.id, case, {**flight, "n_points": 200}, method="pk").flutter


def write_plots(fx: FictusClient, model: Model, nominal: float, flight: dict, out: Path, n_points: int) -> list[Path]:
    """Download PNG plots from the service's plot endpoints."""
    k_fine = np.geomspace(0.03 * nominal, 21.0 * nominal, n_points)
    files = {
        "frequencies_vs_k_theta.png": fx.sweep(model.id, {PARAM: k_fine}, format="png", n_modes=6),
        "flutter_boundary_vs_k_theta.png": fx.sweep(model.id, {PARAM: k_fine}, flutter=flight, format="png",
                                                    frequencies=False),
        "rfa_fit_terms.png": fx.rfa_plot(model.id, [(0, 0), (1, 1)], format="png"),
    }
    for label, value in (("coupled", nominal), ("decoupled", DECOUPLED_FRACTION * nominal)):
        case = {PARAM: value}
        files[f"root_locus_{label}.png"] = fx.root_locus(model.id, case, flight, format="png")
        files[f"vg_{label}.png"] = fx.root_locus(model.id, case, flight, format="png", plot="vg")
    paths = []
    for name, data in files.items():
        p = out / name
        p.write_bytes(data)
        paths.append(p)
    return paths


def _csv(path: Path, heads: list[str], rows: list[list]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(heads)
        w.writerows([["" if v is None or (isinstance(v, float) and not np.isfinite(v)) else v for v in r] for r in rows])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("store_study"), help="Output directory for tables and plots.")
    ap.add_argument("--model", help="Model id (default: the bundled example).")
    ap.add_argument("--points", type=int, default=80, help="k_theta grid points of the plots.")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    flight = matched(RHO, V_range=V_RANGE)
    with FictusClient() as fx:
        model = find_example(fx, args.model)
        nominal = nominal_of(model)
        units = next((v.get("units") for v in model.definition["variations"] if v["name"] == PARAM), None) or ""
        print(f"model {model.id}: {model.name}\nnominal {PARAM} = {nominal:g} {units}; "
              f"matched flight rho = {RHO} kg/m^3, V = {V_RANGE[0]:g}..{V_RANGE[1]:g} m/s\n")
        heads, rows = study_table(fx, model, nominal, flight)
        print("Frequencies (Eq. 23) and state-space flutter (Eq. 14) vs k_theta\n" + table(heads, rows) + "\n")
        _csv(args.out / "store_study.csv", heads, rows)
        heads2, rows2 = coupling_table(fx, model, nominal, flight)
        print("Coupled vs decoupled: FM accuracy and flutter by state space vs p-k\n" + table(heads2, rows2) + "\n")
        _csv(args.out / "coupling.csv", heads2, rows2)
        for p in write_plots(fx, model, nominal, flight, args.out, args.points):
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
