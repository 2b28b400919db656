"""Root tracking of a Roger-fit model: points, unresolved steps and time of the searches, in eigvals-equivalents.

    python benchmarks/bench_tracking.py [--reps 5] [--system tests/data/dlm_roger_system.npz]

The system is the seeded doublet-lattice example at k_theta = 100 N*m/rad as
the service assembles it (14 modes, automatic fit: Roger with 6 lag roots,
each once per mode: 112 states; ``tests/data/dlm_roger_system.npz``).  Its
lag roots leave s = 0 as crowds of 14 coincident roots, which a tracker that
splits every step it cannot tell apart chases towards V = 0.  For matched
sea-level flight from 20 and from 0 m/s to 200 m/s and for a non-matched
sweep at 100 m/s, the crossing search (``flutter_search``) and the drawn locus
(``root_locus``, every step resolved; and with ``resolve_lags=False``, as the
service draws it when lag branches are not shown) are timed on one BLAS thread (best of
``--reps``); each row gives the points tracked, those below the range's low
end, the steps left unresolved, the time and its ratio to one
:func:`numpy.linalg.eigvals` of the 112 x 112 Eq. 14 matrix measured in the
same run.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from _server import ROOT, eigvals_ms, table  # noqa: I001

FLIGHTS = {
    "matched, V 20-200 m/s": {"condition": "matched", "rho": 1.225, "V_range": (20.0, 200.0)},
    "matched, V 0-200 m/s": {"condition": "matched", "rho": 1.225, "V_range": (0.0, 200.0)},
    "nonmatched, V 100 m/s, q 0-20 kPa": {"condition": "nonmatched", "V": 100.0, "q_range": (0.0, 20000.0)},
}


def load(path: Path):  # noqa: ANN201
    from app.numerics.statespace import AeroelasticSystem

    z = np.load(path, allow_pickle=False)
    return AeroelasticSystem(*(z[k] for k in ("GM", "GB", "GK", "A0", "A1", "A2", "D", "E", "R")), b=float(z["b"]),
                             k_range=tuple(z["k_range"]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--system", type=Path, default=ROOT / "tests" / "data" / "dlm_roger_system.npz")
    args = ap.parse_args()

    from app.numerics.stability import flutter_search, root_locus

    system = load(args.system)
    rows = []
    with threadpool_limits(1):
        A = system._stack(np.array([6125.0]), np.array([100.0]), 1.225)[0]
        unit = eigvals_ms(A, reps=100)
        for name, kw in FLIGHTS.items():
            q_lo = kw["q_range"][0] if "q_range" in kw else 0.5 * kw["rho"] * kw["V_range"][0] ** 2
            for what, fn in (("flutter search", flutter_search), ("root locus", root_locus),
                             ("root locus, lags not shown", lambda s, **k: root_locus(s, resolve_lags=False, **k))):
                best, out = np.inf, None
                for _ in range(args.reps):
                    t = time.perf_counter()
                    out = fn(system, **kw)
                    best = min(best, time.perf_counter() - t)
                locus = out.root_locus if what == "flutter search" else out
                rows.append([name, what, locus.q.size, int(np.count_nonzero(locus.q < q_lo * (1 - 1e-12))),
                             locus.unresolved_steps, f"{best * 1e3:.0f}", f"{best * 1e3 / unit:.0f}"])
    print(table(f"Root tracking on the 112-state Roger system (one eigvals = {unit:.2f} ms)",
                ["flight", "tracking", "points", "below range", "unresolved", "ms", "eigvals-equivalents"], rows))


if __name__ == "__main__":
    main()
