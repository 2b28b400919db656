"""Flutter of the wing/tip-store example vs the pitch-spring stiffness.

One fictitious-mass state-space model (n_f = 14, basic = coupled spring, one
Eq. 13 fit) against the exact direct full-order flutter of every actual case
(:func:`app.examples.wing_aero.direct_flutter`), for spring values from -97 %
to +2000 % of nominal.  Writes ``flutter_vs_k_theta.png`` and prints a table;
also reports the decoupled store-pitch root with ``GB_ba`` (Eq. 21) and ``GB_b``
(Eq. 15), as the paper's Table 5.

Usage::

    .venv/bin/python examples/store_flutter_study.py --out /tmp/store_flutter
"""

from __future__ import annotations

import numpy as np
from _spring_study import HZ, plot_flutter_vs_k_theta, spring_ratios, study_arguments

from app.examples.wing import make_wing_store  # noqa: E402
from app.examples.wing_aero import (  # noqa: E402
    direct_flutter,
    flight_condition,
    fm_aeroelastic_model,
)
from app.numerics.stability import flutter_search  # noqa: E402


def main(argv=None) -> int:
    args, out = study_arguments(__doc__, argv)
    wing = make_wing_store()
    fc = flight_condition()
    ratios = spring_ratios(args.n)
    models = {"Roger, 5 lags": fm_aeroelastic_model(wing, method="roger"),
              "MS, 8 lags": fm_aeroelastic_model(wing, method="minimum_state")}
    rows = []
    for r in ratios:
        kt = r * wing.k_theta
        d = direct_flutter(wing, kt)
        row = {"ratio": r, "k_theta": kt, "q_d": d.q, "w_d": d.omega}
        for name, fm in models.items():
            f = flutter_search(fm.system(kt), V_range=fc.V_range, condition="matched",
                               rho=fc.rho, n_points=41).flutter
            row[name] = (f.q, f.omega) if f else (np.nan, np.nan)
        rows.append(row)

    print(f"{'k_theta':>9} {'change':>8} {'q_F direct':>11} {'f_F direct':>10} | "
          + " | ".join(f"{n:^28}" for n in models))
    print(f"{'N m/rad':>9} {'%':>8} {'Pa':>11} {'Hz':>10} | "
          + " | ".join(f"{'q_F Pa':>9} {'dq %':>8} {'dw %':>8}" for _ in models))
    for row in rows:
        line = (f"{row['k_theta']:9.2f} {100 * (row['ratio'] - 1):+8.1f} {row['q_d']:11.1f} "
                f"{row['w_d'] * HZ:10.3f}")
        for name in models:
            q, w = row[name]
            line += f" | {q:9.1f} {100 * (q / row['q_d'] - 1):+8.3f} {100 * (w / row['w_d'] - 1):+8.3f}"
        print(line)

    # Table 5 analogue: decoupled store-pitch root at a subcritical q.
    from app.numerics.statespace import FlightConditions

    cond = FlightConditions.matched_from_q([1000.0], fc.rho)
    fm = models["Roger, 5 lags"]
    kd = wing.k_theta_decoupled
    r_ba = np.linalg.eigvals(fm.system(kd, "GB_ba").state_matrices(cond)[0])
    r_b = np.linalg.eigvals(fm.system(kd, "GB_b").state_matrices(cond)[0])
    target = 2 * np.pi * 5.0j
    pick = lambda r: r[np.argmin(np.abs(r - target))]  # noqa: E731
    print(f"\ndecoupled store-pitch root at q = 1000 Pa: GB_ba {pick(r_ba):.3f}, GB_b {pick(r_b):.3f} (1/s)")

    curves = [("direct (exact)", [r["q_d"] for r in rows], [r["w_d"] for r in rows], {"color": "k", "lw": 2})]
    curves += [(f"FM, {name}", [r[name][0] for r in rows], [r[name][1] for r in rows],
                {"marker": mk, "ls": "none", "mfc": "none"}) for name, mk in zip(models, ("o", "s"))]
    plot_flutter_vs_k_theta(wing, np.array([r["k_theta"] for r in rows]), curves,
                            "Wing + tip store: FM model (n_f = 14) vs direct flutter, sea level",
                            out / "flutter_vs_k_theta.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
