"""Open- and closed-loop flutter of the wing/tip store vs the pitch-spring stiffness.

The paper's Table 4 (Karpel & Wieseman 1994) on the example wing: ONE
fictitious-mass state-space model (n_f = 14, basic = coupled spring with the
flap mass, one Roger fit of ``[Q_bb | Q_bc]``, Eqs. 8-17, 21) against separate
direct state-space models (16 modes of each actual structure, their own
projection and fit), open loop and closed loop (outboard trailing-edge flap,
third-order 30 Hz actuator, tip pitch-rate law ``beta_c = g theta_tip'``,
:mod:`app.examples.wing_control`), for spring values from 3 % to 2100 % of
nominal.  Prints a Table 4-like comparison and the sweep, and writes
``closed_loop_vs_k_theta.png``.

Usage::

    .venv/bin/python examples/closed_loop_store_study.py --out /tmp/closed_loop
"""

from __future__ import annotations

import time

import numpy as np
from _spring_study import HZ, plot_flutter_vs_k_theta, spring_ratios, study_arguments
from threadpoolctl import threadpool_limits  # noqa: E402

from app.examples.wing import DECOUPLED_FRACTION, make_wing_store  # noqa: E402
from app.examples.wing_aero import flight_condition  # noqa: E402
from app.examples.wing_control import (  # noqa: E402
    PITCH_RATE_GAIN,
    direct_closed_loop_model,
    fm_closed_loop_model,
)


def _qw(res):
    f = res.flutter
    return (f.q, f.omega) if f is not None else (np.nan, np.nan)


def main(argv=None) -> int:
    args, out = study_arguments(__doc__, argv, gain={"type": float, "default": PITCH_RATE_GAIN,
                                                     "help": "tip pitch-rate gain, rad of flap per rad/s"})
    wing = make_wing_store()
    fc = flight_condition()
    ratios = spring_ratios(args.n)
    t0 = time.perf_counter()
    rows = []
    # Single-threaded BLAS: the ~100-state eigenproblems only lose to thread overhead.
    with threadpool_limits(1):
        fm = fm_closed_loop_model(wing)
        for r in ratios:
            kt = r * wing.k_theta
            models = {"direct": direct_closed_loop_model(wing, kt), "fm": fm.model(kt)}
            row = {"ratio": r, "k_theta": kt}
            for name, m in models.items():
                kw = dict(V_range=fc.V_range, rho=fc.rho)
                row[name, "open"] = _qw(m.flutter(0.0, **kw))
                row[name, "closed"] = _qw(m.flutter(args.gain, **kw))
            rows.append(row)
    elapsed = time.perf_counter() - t0

    def err(row, loop, i):
        return 100.0 * (row["fm", loop][i] / row["direct", loop][i] - 1.0)

    print(f"Table 4 analogue (sea level, tip pitch-rate gain g = {args.gain:g} s)")
    print(f"{'pitch spring':<12} {'loop':<7} | {'direct (16 modes)':^19} | {'fictitious mass (14 modes)':^41}")
    print(f"{'':<12} {'':<7} | {'q_F Pa':>9} {'f_F Hz':>9} | {'q_F Pa':>9} {'f_F Hz':>9} "
          f"{'q_F err %':>10} {'w_F err %':>10}")
    for label, r in (("coupled", 1.0), ("decoupled", DECOUPLED_FRACTION)):
        row = next(x for x in rows if np.isclose(x["ratio"], r))
        for loop in ("open", "closed"):
            (qd, wd), (qf, wf) = row["direct", loop], row["fm", loop]
            print(f"{label if loop == 'open' else '':<12} {loop:<7} | {qd:9.1f} {wd * HZ:9.3f} | "
                  f"{qf:9.1f} {wf * HZ:9.3f} {err(row, loop, 0):+10.3f} {err(row, loop, 1):+10.3f}")

    print(f"\nSweep over k_theta ({len(ratios)} values, {elapsed:.1f} s)")
    print(f"{'k_theta':>8} {'change':>8} | {'open: q_F dir':>13} {'f_F':>7} {'dq %':>7} {'dw %':>7} | "
          f"{'closed: q_F dir':>15} {'f_F':>7} {'dq %':>7} {'dw %':>7} | {'loop effect %':>13}")
    worst = {"open": [0.0, 0.0], "closed": [0.0, 0.0]}
    for row in rows:
        line = f"{row['k_theta']:8.2f} {100 * (row['ratio'] - 1):+8.1f}"
        for loop, w in (("open", 13), ("closed", 15)):
            qd, wd = row["direct", loop]
            eq, ew = err(row, loop, 0), err(row, loop, 1)
            worst[loop] = [max(worst[loop][0], abs(eq)), max(worst[loop][1], abs(ew))]
            line += f" | {qd:{w}.1f} {wd * HZ:7.2f} {eq:+7.3f} {ew:+7.3f}"
        effect = 100.0 * (row["direct", "closed"][0] / row["direct", "open"][0] - 1.0)
        print(line + f" | {effect:+13.1f}")
    for loop in ("open", "closed"):
        print(f"largest FM error, {loop} loop: q_F {worst[loop][0]:.3f} %, omega_F {worst[loop][1]:.3f} %")

    curves = []
    for loop, color, mk in (("open", "k", "o"), ("closed", "tab:red", "s")):
        curves.append((f"direct, {loop} loop", [r["direct", loop][0] for r in rows], [r["direct", loop][1] for r in rows],
                       {"color": color, "lw": 2}))
        curves.append((f"FM (n_f = 14), {loop} loop", [r["fm", loop][0] for r in rows], [r["fm", loop][1] for r in rows],
                       {"color": color, "marker": mk, "ls": "none", "mfc": "none"}))
    plot_flutter_vs_k_theta(wing, np.array([r["k_theta"] for r in rows]), curves,
                            f"Wing + tip store, open and closed loop (tip pitch rate, g = {args.gain:g} s)",
                            out / "closed_loop_vs_k_theta.png", figsize=(7.5, 7.5))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
