"""Build time of the automatic RFA (``rfa: {"method": "auto"}``): 14 modes x 14 k x 5 design points.

The store case of the bundled example (fictitious-mass model, basic = nominal
spring) with five design points, spring at 1, 0.03, 0.2, 3 and 20x nominal.
The automatic fit runs the p-k pre-passes, the Minimum-State fits with
increasing lags, their state-space checks and (when needed) the Roger
fallback.  Two design-flight cases: the two derived non-matched sweeps used
when a model gives no flight (the default) and one matched sea-level sweep.
The reference measured in the same run is the former default fit alone
(Minimum-State, 8 lags, normalization weights, no certificate).  Target: the
automatic build within 10 s on this machine.  Run::

    python benchmarks/bench_rfa_auto.py
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.examples.wing import make_wing_store  # noqa: E402
from app.examples.wing_aero import fm_aeroelastic_model, flight_condition  # noqa: E402
from app.numerics.aeroelastic import structural_matrices  # noqa: E402
from app.numerics.fm import solve_variations  # noqa: E402
from app.numerics.rfa import fit_minimum_state  # noqa: E402
from app.numerics.rfa_auto import DesignPoint, default_design_flights, fit_auto  # noqa: E402

RATIOS = (1.0, 0.03, 0.2, 3.0, 20.0)
TARGET_S = 10.0


def main() -> None:
    wing = make_wing_store()
    fm = fm_aeroelastic_model(wing, method="roger")
    n, nk = fm.Q_bb.shape[1], fm.k.size
    V = np.array([[r * wing.k_theta] for r in RATIOS])
    GM, GB, GK = structural_matrices(solve_variations(fm.reduced, V))
    points = [DesignPoint(f"{r}x", {"k_theta": r * wing.k_theta}, GM[i], GB[i], GK[i]) for i, r in enumerate(RATIOS)]
    fc = flight_condition()
    flights = {
        "derived (default)": default_design_flights(points[0].GK, fm.Q_bb[0], float(fm.reduced.omega_b.min()),
                                                    fm.b, float(fm.k.max())),
        "matched sea level": [dict(condition="matched", rho=fc.rho, V_range=fc.V_range)],
    }
    t0 = time.perf_counter()
    fit_minimum_state(fm.k, fm.Q_bb, None, n_lags=8)
    t_ref = time.perf_counter() - t0
    print(f"{n} modes x {nk} k x {len(points)} design points; reference: former default fit "
          f"(Minimum-State 8 lags, no certificate) {t_ref:.2f} s")
    print(f"{'design flight':>18} | {'time s':>7} {'ratio':>7} {'target':>7} | {'kept':>14} {'lags':>4} "
          f"{'states':>6} {'fits':>4} {'passed':>6} {'worst diff':>10}")
    for name, fl in flights.items():
        t0 = time.perf_counter()
        res = fit_auto(fm.k, fm.Q_bb, points, fm.b, fl)
        t = time.perf_counter() - t0
        c = res.certificate
        diffs = [max(abs(d["q_difference"]), abs(d["omega_difference"])) for d in c["design_points"]
                 if d["q_difference"] is not None]
        worst = max(diffs) if diffs else float("nan")
        print(f"{name:>18} | {t:7.2f} {t / t_ref:7.1f} {'ok' if t <= TARGET_S else 'MISS':>7} | {c['method']:>14} "
              f"{c['n_lags']:4d} {c['n_aero_states']:6d} {len(c['tried']):4d} {str(c['passed']):>6} {worst:10.2e}")


if __name__ == "__main__":
    argparse.ArgumentParser(description=__doc__.split("\n")[0]).parse_args()
    main()
