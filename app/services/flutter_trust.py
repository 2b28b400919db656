"""Per-crossing error estimates and design sensitivities of flutter answers on a cached model.

Every crossing of a flutter answer carries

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

Closed-loop crossings carry both from the left and right eigenvectors of the
closed-loop state matrix (:mod:`app.numerics.control.closed_loop_sensitivity`):
the same derivatives plus those of the control mass coupling ``M_c`` (Eq. 11)
and of a gain schedule, the same structural residual, and the fit's mismatch
on the structural rows' structural and control columns.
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


def _table(entry: CachedModel, n: int, cols: int | None = None):  # noqa: ANN202
    """The table's spline on the structural rows (first ``cols`` columns), built once per cached model when small."""
    from app.numerics.sensitivity import table_on_axis

    c = n if cols is None else cols
    attr = "_gaf_on_axis" if c == n else f"_gaf_on_axis_{c}"
    t = getattr(entry, attr, None)
    if t is None:
        t = table_on_axis(entry.aero.k, entry.aero.Q_b, n, c)
        # 4 cubic coefficients per interval, real and imaginary parts, c x c terms.
        if 4 * len(entry.aero.k) * 2 * c * c * 8 <= _SPLINE_CACHE_BYTES:
            setattr(entry, attr, t)  # the entry is per build version, so is the table
    return t


def annotate(entry: CachedModel, body, vals: np.ndarray, res, out: list[dict[str, Any]],  # noqa: ANN001
             threshold: float, solution=None, keep: dict | None = None) -> None:  # noqa: ANN001
    """Add ``error_estimate`` and ``sensitivities`` to the crossing records ``out`` (same order as ``res``).

    ``keep`` is the search's (:func:`app.services.stability._solve_flutter`): a closed loop's
    ``"assembly"`` is taken from it, and its crossings' right eigenvectors are left in ``"vectors"``.
    """
    from app.numerics.aeroelastic import structural_matrices
    from app.numerics.sensitivity import (
        flutter_error,
        flutter_perturbation,
        rfa_on_axis,
        structural_error_matrix,
    )

    aero = entry.aero
    sol = solution if solution is not None else entry.solve(vals)
    GM, GB, GK = (a[0] for a in structural_matrices(sol, np.asarray(entry.reduced.GB_b), body.damping))
    n = GM.shape[0]
    if body.loop == "closed":
        _annotate_closed(entry, body, vals, res, out, threshold, sol, (GM, GB, GK), keep)
        return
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
    _records(entry, out, est, dq, dw, threshold)


def _annotate_closed(entry: CachedModel, body, vals: np.ndarray, res, out: list[dict[str, Any]],  # noqa: ANN001
                     threshold: float, sol, matrices, keep: dict | None = None) -> None:  # noqa: ANN001
    """:func:`annotate` for closed-loop crossings: the closed-loop eigenvalue perturbation.

    The sensitivities take the derivatives of ``GM_ba, GB_ba, GK_ba`` (Eqs.
    16, 17, 21), of the control mass coupling ``M_c`` (Eq. 11, when mass
    variations move it) and of a gain schedule's gains through the
    closed-loop assembly; the estimate takes the structural residual and the
    Eq. 13 fit's mismatch to the table on the structural rows (the
    structural block and the control columns the loop drives) through the
    closed-loop eigenvectors (:mod:`app.numerics.control.closed_loop_sensitivity`).
    """
    from app.numerics.control.closed_loop_sensitivity import closed_loop_flutter_error, closed_loop_perturbation
    from app.numerics.sensitivity import rfa_on_axis, structural_error_matrix
    from app.numerics.statespace import AeroelasticSystem
    from app.services.stability import _law

    aero = entry.aero
    cs = list(res.crossings)
    if not cs:
        return
    GM, GB, GK = matrices
    n = GM.shape[0]
    system = AeroelasticSystem.from_rfa(GM, GB, GK, aero.rfa, aero.b, k_range=aero.k_range)
    law = _law(entry, body.law, vals[0])
    q = np.array([c.q for c in cs], dtype=float)
    lam = np.array([c.eigenvalue.real if c.kind == "divergence" else complex(c.eigenvalue.real, c.omega) for c in cs],
                   dtype=complex)
    kw = {"rho": cs[0].rho} if cs[0].rho is not None else {"V": float(cs[0].V)}
    dGM, dGB, dGK = _matrix_derivatives(entry, vals, body.damping)
    dMc = np.asarray(entry.dMc, dtype=float) if np.size(entry.dMc) else None
    try:
        with np.errstate(all="ignore"):
            pert = closed_loop_perturbation(system, entry.control.actuators, entry.C_s, law, q, lam,
                                            M_cb=entry.control_mass(vals[0]),
                                            assembly=(keep or {}).get("assembly"), **kw)
            if keep is not None:
                keep["vectors"] = pert.x
            dGK_err = structural_error_matrix(sol.GM_ba[0], sol.chi_a[0], sol.lambda_a[0], sol.error[0])
            # The structural residual is one more direction of the same complex-step assembly.
            P = dGK.shape[0]
            dlaw = _law_derivatives(entry, body, vals)
            dq, dw = pert.response(dGM=_pad(dGM), dGB=_pad(dGB), dGK=np.concatenate([dGK, dGK_err[None]]),
                                   dM_c=None if dMc is None else _pad(dMc),
                                   dlaw=None if dlaw is None else tuple(_pad(x) for x in dlaw))
            structural = dq[:, P], dw[:, P]
            dq, dw = dq[:, :P], dw[:, :P]
            cols = n + len(entry.control.actuators)
            est = closed_loop_flutter_error(pert, dGK_structural=dGK_err, aero_fit=rfa_on_axis(aero.rfa, n, cols),
                                            aero_table=_table(entry, n, cols), structural_response=structural)
    except (ValueError, ArithmeticError):
        # A singular eigenproblem at a crossing: the answer stands, flagged as unestimated.
        nan = np.full(len(cs), np.nan)
        est = {"q": nan, "omega": nan, "structural": nan, "aerodynamic": nan}
        dq = dw = np.full((len(cs), len(entry.names)), np.nan)
    _records(entry, out, est, dq, dw, threshold)


def _pad(d: np.ndarray) -> np.ndarray:
    """Derivatives ``d`` (P, ...) with one more, zero direction appended (P + 1, ...)."""
    d = np.asarray(d, dtype=float)
    return np.concatenate([d, np.zeros((1,) + d.shape[1:])])


def _law_derivatives(entry: CachedModel, body, vals: np.ndarray):  # noqa: ANN001, ANN202
    """Central differences of a gain-scheduled law's matrices in each parameter, or None for a fixed law.

    The schedule is piecewise linear in its parameter, so the difference is
    exact within an interval.
    """
    from app.schemas.models import LawSpec
    from app.services.stability import _law

    spec = body.law if body.law is not None else LawSpec.model_validate(entry.definition_control["law"])
    if spec.schedule is None:
        return None
    h = _steps(entry, vals[0])
    out = []
    for j in range(vals.shape[1]):
        plus, minus = vals[0].copy(), vals[0].copy()
        plus[j] += h[j]
        minus[j] -= h[j]
        lp, lm = _law(entry, body.law, plus), _law(entry, body.law, minus)
        out.append([(getattr(lp, f) - getattr(lm, f)) / (2.0 * h[j]) for f in ("A_c", "B_c", "C_c", "D_c")])
    return tuple(np.stack([o[i] for o in out]) for i in range(4))


def _records(entry: CachedModel, out: list[dict[str, Any]], est: dict, dq: np.ndarray, dw: np.ndarray,
             threshold: float) -> None:
    """Write the estimates and sensitivities of each crossing into its record."""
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


def estimate_warnings(flutter: dict | None, divergence: dict | None, *, full_order: bool = True) -> list[str]:
    """Plain-language warnings for the answer's decisive crossings whose estimate is flagged.

    ``full_order=False``: the model has no full-order ``K``, ``M`` (an external modal basis), so
    neither a residual nor a validation job can check it.
    """
    out = []
    for name, c in (("flutter", flutter), ("divergence", divergence)):
        est = (c or {}).get("error_estimate")
        if not est or not est["flagged"]:
            continue
        if est["q_relative"] is None and not full_order:
            out.append(f"{name}: no error estimate could be formed: the model comes from an external modal basis "
                       "without the full-order K and M, whose residual the estimate needs (nor can a validation job "
                       "run); check it against a direct analysis of the full model")
        elif est["q_relative"] is None:
            out.append(f"{name}: no error estimate could be formed (no full-order residual, or the estimate "
                       "failed); check the answer with a validation job")
        else:
            out.append(f"{name}: estimated error of q {100 * est['q_relative']:.2g} % exceeds the threshold "
                       f"{100 * est['threshold']:.2g} % (structural {_pct(est['structural'])}, aerodynamic "
                       f"{_pct(est['aerodynamic'])}{_direction(est)})")
    return out


def _direction(est: dict) -> str:
    """Where the signed parts, ``(q - q_true) / q_true``, put the answer: ``"; this q is likely low"``, or ``""``."""
    parts = [est[k] for k in ("structural", "aerodynamic") if est[k] is not None]
    s = sum(parts)
    if not parts or s == 0.0:
        return ""
    return f"; signed as q - q_true, so this q is likely {'low' if s < 0 else 'high'} by about {100 * abs(s):.2g} %"


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:+.2g} %"


def _num(x) -> float | None:  # noqa: ANN001
    x = float(x)
    return x if np.isfinite(x) else None
