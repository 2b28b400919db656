"""Batched flutter sweep of the example on one thread: time per variation in eigvals-equivalents.

    python benchmarks/bench_sweep.py [--variations 1000] [--repeat 3]

The example wing+store FM model (14 modes + 8 Minimum-State lag states, 36
states), a log-spaced sweep of the pitch spring from 3 % to 2100 % of nominal
in matched sea-level flight (the sweep job of ``bench_stability.py``, without
the HTTP and database layers).  One BLAS thread, one sweep thread.  Each row
gives the time per variation and its ratio to one :func:`numpy.linalg.eigvals`
of a 36 x 36 Eq. 14 matrix of the same model, measured in the same run (the
"eigvals-equivalents" per variation).  ``tracked`` is the per-variation
tracked locus for every variation; ``continued`` tracks anchors only and
continues the deciding crossings between them (the default); the last
columns compare the two answers.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from _server import eigvals_ms, table  # noqa: I001


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variations", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    from app.examples.wing import make_wing_store
    from app.examples.wing_aero import fm_aeroelastic_model
    from app.numerics.fm import solve_variations
    from app.numerics.stability import flutter_sweep

    wing = make_wing_store()
    fm = fm_aeroelastic_model(wing, method="minimum_state")
    r = fm.rfa
    ks = wing.k_theta * np.geomspace(0.03, 21.0, args.variations)
    sol = solve_variations(fm.reduced, ks[:, None])
    GM, GB, GK = sol.GM_ba, sol.GB_ba(), sol.GK_ba
    kw = dict(condition="matched", rho=1.225, V_range=(1.0, 110.0), k_range=(float(fm.k[0]), float(fm.k[-1])),
              workers=1)
    A = fm.system(wing.k_theta)._stack(np.array([2000.0]), np.sqrt([2 * 2000.0 / 1.225]), 1.225)[0]
    nv = ks.size

    with threadpool_limits(1):
        def best(fn, reps):  # noqa: ANN001, ANN202
            ts = []
            for _ in range(reps):
                t = time.perf_counter()
                out = fn()
                ts.append(time.perf_counter() - t)
            return min(ts), out

        t_eig = eigvals_ms(A) / 1e3
        rows = []
        res = {}
        for label, cont in (("tracked (every variation)", False), ("continued (default)", True)):
            flutter_sweep(GM[:64], GB[:64], GK[:64], r.A0, r.A1, r.A2, r.D, r.E, r.R, fm.b, continuation=cont, **kw)
            t, res[label] = best(lambda: flutter_sweep(GM, GB, GK, r.A0, r.A1, r.A2, r.D, r.E, r.R, fm.b,
                                                       continuation=cont, **kw), args.repeat)
            rows.append([label, nv, f"{t * 1e3:.0f}", f"{t / nv * 1e3:.3f}", f"{t / nv / t_eig:.1f}"])
        a, b = res["tracked (every variation)"], res["continued (default)"]
        with np.errstate(invalid="ignore"):
            dF = np.nanmax(np.abs(b.q_F - a.q_F) / a.q_F, initial=0.0)
            dD = np.nanmax(np.abs(b.q_D - a.q_D) / a.q_D, initial=0.0)
        same_set = bool(np.array_equal(np.isnan(a.q_F), np.isnan(b.q_F)) and np.array_equal(np.isnan(a.q_D), np.isnan(b.q_D))
                        and np.array_equal(a.mode, b.mode) and np.array_equal(a.mode_D, b.mode_D))
        for row in rows:
            row += [f"{dF:.1e}", f"{dD:.1e}", "yes" if same_set else "NO"] if row is rows[-1] else ["", "", ""]
    print(table(f"Flutter sweep of the example, one thread (eigvals of {A.shape[0]} x {A.shape[0]}: "
                f"{t_eig * 1e3:.3f} ms)",
                ["method", "variations", "total ms", "ms / variation", "eigvals-equivalents",
                 "max |dq_F|/q_F", "max |dq_D|/q_D", "same crossings"], rows))


if __name__ == "__main__":
    main()
