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
    """``dGM/dp, dGB/dp, dGK/dp`` of the case, shape (P, n, n) each."""
    from app.numerics.aeroelastic import structural_matrices

    red = entry.reduced
    dGM, dGK = np.asarray(red.dM_b, dtype=float), np.asarray(red.dK_b, dtype=float)
    P, n = dGM.shape[0], red.n_f
    if damping == "GB_b" or P == 0:
        return dGM, np.zeros((P, n, n)), dGK
    h = _steps(entry, vals[0])
    pm = np.repeat(vals, 2 * P, axis=0)
    idx = np.arange(P)
    pm[2 * idx, idx] += h
    pm[2 * idx + 1, idx] -= h
    _, GB, _ = structural_matrices(entry.solve(pm), np.asarray(red.GB_b), damping)
    dGB = (GB[0::2] - GB[1::2]) / (2.0 * h[:, None, None])
    return dGM, dGB, dGK


def annotate(entry: CachedModel, body, vals: np.ndarray, res, out: list[dict[str, Any]],  # noqa: ANN001
             threshold: float) -> None:
    """Add ``error_estimate`` and ``sensitivities`` to the crossing records ``out`` (same order as ``res``)."""
    from app.numerics.aeroelastic import structural_matrices
    from app.numerics.sensitivity import (
        flutter_error,
        flutter_perturbation,
        rfa_on_axis,
        structural_error_matrix,
        table_on_axis,
    )

    if body.loop == "closed":
        for rec in out:
            rec["error_estimate"] = None
            rec["sensitivities"] = None
        return
    aero = entry.aero
    sol = entry.solve(vals)
    GM, GB, GK = (a[0] for a in structural_matrices(sol, np.asarray(entry.reduced.GB_b), body.damping))
    n = GM.shape[0]
    table = table_on_axis(aero.k, aero.Q_b, n)
    pk = body.method == "pk"
    fit = table if pk else rfa_on_axis(aero.rfa, n)
    dGK_err = structural_error_matrix(sol.GM_ba[0], sol.chi_a[0], sol.lambda_a[0], sol.error[0])
    dGM, dGB, dGK = _matrix_derivatives(entry, vals, body.damping)
    for c, rec in zip(res.crossings, out):
        omega = 0.0 if c.kind == "divergence" else float(c.omega)
        kw = {"rho": c.rho} if c.rho is not None else {"V": float(c.V)}
        with np.errstate(all="ignore"):
            est = flutter_error(GM, GB, GK, aero.b, float(c.q), omega, dGK_structural=dGK_err, aero_fit=fit,
                                aero_table=None if pk else table, **kw)
            pert = flutter_perturbation(GM, GB, GK, fit, aero.b, float(c.q), omega, **kw)
            dF = -omega**2 * dGM + 1j * omega * dGB + dGK
            dq, dw = pert.response(dF) if dF.shape[0] else (np.zeros(0), np.zeros(0))
        rec["error_estimate"] = {
            "q_relative": _num(est["q"]),
            "omega_relative": _num(est["omega"]),
            "structural": _num(est["structural"]),
            "aerodynamic": _num(est["aerodynamic"]),
            "threshold": float(threshold),
            "flagged": bool(not (est["q"] <= threshold)),
        }
        rec["sensitivities"] = {
            "dq_dp": {name: _num(v) for name, v in zip(entry.names, np.atleast_1d(dq))},
            "domega_dp": {name: _num(v) for name, v in zip(entry.names, np.atleast_1d(dw))},
        }


def _num(x) -> float | None:  # noqa: ANN001
    x = float(x)
    return x if np.isfinite(x) else None
