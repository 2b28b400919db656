"""Per-crossing error estimates and design sensitivities of flutter answers on a cached model.

Every open-loop crossing of a flutter answer carries

* ``error_estimate``: the estimated relative error of ``q`` (and ``omega``)
  from the reduced model's structural residual (the fictitious-mass modes'
  energy-norm frequency errors) and, for state-space answers, from the
  mismatch between the Eq. 13 fit and the interpolated table at the
  crossing's ``k`` (:func:`app.numerics.sensitivity.flutter_error`), flagged
  above a threshold;
* ``sensitivities``: ``dq/dp`` and ``d omega/dp`` for every variation
  parameter, from the left and right flutter eigenvectors with the
  derivatives of ``GM_ba, GK_ba`` (Eqs. 16-17: ``dM_pb, dK_pb``) and of
  ``GB_ba`` (Eq. 21, by a central difference of the reduced solution).

Closed-loop crossings carry neither (the loop's states are not in the
structural flutter matrix): both fields are None there.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.services.queries import CachedModel

#: Relative step of the central difference of GB_ba (Eq. 21) in each parameter.
_GB_STEP = 1e-5


def _steps(entry: CachedModel, v: np.ndarray) -> np.ndarray:
    nominal = np.asarray(entry.reduced.nominal, dtype=float)
    scale = np.maximum(np.abs(v), np.abs(nominal))
    return _GB_STEP * np.where(scale > 0, scale, 1.0)


def _matrix_derivatives(entry: CachedModel, vals: np.ndarray, damping: str):  # noqa: ANN202
    """``dGM/dp, dGB/dp, dGK/dp`` of the case, shape (P, n, n) each.

    ``GM_ba`` and ``GK_ba`` are linear in the values (Eqs. 16-17); ``GB_ba``
    (Eq. 21) is differenced centrally on the Eq. 23 eigensolution of the
    perturbed cases (no error estimate needed there).
    """
    from app.numerics.fm import damping_GB_ba

    red = entry.reduced
    dGM, dGK = np.asarray(red.dM_b, dtype=float), np.asarray(red.dK_b, dtype=float)
    P, n = dGM.shape[0], red.n_f
    if damping == "GB_b" or P == 0:
        return dGM, np.zeros((P, n, n)), dGK
    h = _steps(entry, vals[0])
    delta = np.repeat(vals - red.basic_values[None, :], 2 * P, axis=0)
    idx = np.arange(P)
    delta[2 * idx, idx] += h
    delta[2 * idx + 1, idx] -= h
    GM = np.eye(n) + np.tensordot(delta, dGM, axes=(1, 0))                       # Eq. 16
    GK = np.diag(red.omega_b**2) + np.tensordot(delta, dGK, axes=(1, 0))         # Eq. 17
    L = np.linalg.cholesky(GM)
    Li = np.linalg.inv(L)
    lam, Y = np.linalg.eigh(Li @ GK @ np.swapaxes(Li, 1, 2))
    chi = np.swapaxes(Li, 1, 2) @ Y                                              # Eq. 19
    GB = damping_GB_ba(GM, chi, np.sqrt(np.maximum(lam, 0.0)), red.zeta)         # Eq. 21
    dGB = (GB[0::2] - GB[1::2]) / (2.0 * h[:, None, None])
    return dGM, dGB, dGK


#: Largest spline (bytes of coefficients) kept with a cached model; a larger one is rebuilt per query.
_SPLINE_CACHE_BYTES = 16 * 1024**2


def _table(entry: CachedModel, n: int):  # noqa: ANN202
    """The table's spline on the structural block, built once per cached model when it is small."""
    from app.numerics.sensitivity import table_on_axis

    t = getattr(entry, "_gaf_on_axis", None)
    if t is None:
        t = table_on_axis(entry.aero.k, entry.aero.Q_b, n)
        # 4 cubic coefficients per interval, real and imaginary parts, n x n terms.
        if 4 * len(entry.aero.k) * 2 * n * n * 8 <= _SPLINE_CACHE_BYTES:
            entry._gaf_on_axis = t  # the entry is per build version, so is the table
    return t


def annotate(entry: CachedModel, body, vals: np.ndarray, res, out: list[dict[str, Any]],  # noqa: ANN001
             threshold: float, solution=None) -> None:  # noqa: ANN001
    """Add ``error_estimate`` and ``sensitivities`` to the crossing records ``out`` (same order as ``res``)."""
    from app.numerics.aeroelastic import structural_matrices
    from app.numerics.sensitivity import (
        flutter_error,
        flutter_perturbation,
        rfa_on_axis,
        structural_error_matrix,
    )

    if body.loop == "closed":
        for rec in out:
            rec["error_estimate"] = None
            rec["sensitivities"] = None
        return
    aero = entry.aero
    sol = solution if solution is not None else entry.solve(vals)
    GM, GB, GK = (a[0] for a in structural_matrices(sol, np.asarray(entry.reduced.GB_b), body.damping))
    n = GM.shape[0]
    table = _table(entry, n)
    pk = body.method == "pk"
    fit = table if pk else rfa_on_axis(aero.rfa, n)
    dGK_err = structural_error_matrix(sol.GM_ba[0], sol.chi_a[0], sol.lambda_a[0], sol.error[0])
    dGM, dGB, dGK = _matrix_derivatives(entry, vals, body.damping)
    cs = list(res.crossings)
    if not cs:
        return
    q = np.array([c.q for c in cs], dtype=float)
    omega = np.array([0.0 if c.kind == "divergence" else c.omega for c in cs], dtype=float)
    kw = {"rho": cs[0].rho} if cs[0].rho is not None else {"V": float(cs[0].V)}
    with np.errstate(all="ignore"):
        pert = flutter_perturbation(GM, GB, GK, fit, aero.b, q, omega, **kw)
        est = flutter_error(GM, GB, GK, aero.b, q, omega, dGK_structural=dGK_err, aero_fit=fit,
                            aero_table=None if pk else table, pert=pert, **kw)
        w4 = omega[:, None, None, None]
        dF = -(w4**2) * dGM + 1j * w4 * dGB + dGK                      # (m, P, n, n)
        dq, dw = pert.response(dF)
    for i, rec in enumerate(out):
        rec["error_estimate"] = {
            "q_relative": _num(est["q"][i]),
            "omega_relative": _num(est["omega"][i]),
            "structural": _num(est["structural"][i]),
            "aerodynamic": _num(est["aerodynamic"][i]),
            "threshold": float(threshold),
            "flagged": bool(not (est["q"][i] <= threshold)),
        }
        rec["sensitivities"] = {
            "dq_dp": {name: _num(v) for name, v in zip(entry.names, dq[i])},
            "domega_dp": {name: _num(v) for name, v in zip(entry.names, dw[i])},
        }


def estimate_warnings(flutter: dict | None, divergence: dict | None) -> list[str]:
    """Plain-language warnings for the answer's decisive crossings whose estimate is flagged."""
    out = []
    for name, c in (("flutter", flutter), ("divergence", divergence)):
        est = (c or {}).get("error_estimate")
        if not est or not est["flagged"]:
            continue
        if est["q_relative"] is None:
            out.append(f"{name}: no error estimate could be formed (no full-order residual, or the estimate "
                       "failed); check the answer with a validation job")
        else:
            out.append(f"{name}: estimated error of q {100 * est['q_relative']:.2g} % exceeds the threshold "
                       f"{100 * est['threshold']:.2g} % (structural {_pct(est['structural'])}, aerodynamic "
                       f"{_pct(est['aerodynamic'])})")
    return out


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:+.2g} %"


def _num(x) -> float | None:  # noqa: ANN001
    x = float(x)
    return x if np.isfinite(x) else None
