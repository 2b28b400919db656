"""The control system of a model: actuators, sensors, law and control mass coupling.

Closed-loop queries use the paper's aeroservoelastic augmentation of Eq. 14:
actuator states driven by commands ``delta_c = K(s) y``, sensor outputs from
rows of ``phi_b`` (Eq. 10), and the control mass coupling
``M_cb = chi_b^T M_cf + phi_b^T Delta M_b phi_c`` (Eqs. 7, 11), which for an
FE structure is ``phi_b^T (M + Delta M_b) phi_c``; mass variations of the
actual case add ``phi_b^T Delta M_ba phi_c``.
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from app.errors import InvalidInput
from app.schemas.models import ControlSpec, LawSpec
from app.services.dofs import resolve_dof, resolve_dofs

if TYPE_CHECKING:
    from app.numerics.control.blocks import ControlLaw
    from app.numerics.fm import ReducedModel
    from app.numerics.variations import VariationFamily


@dataclass
class ResolvedControl:
    """A control spec turned into numerics objects on the model's DOFs."""

    actuators: list[Any]
    sensor_dofs: list[int]
    """Distinct DOFs whose phi_b rows the sensors read."""
    sensors: list[Any]
    """app.numerics.control.Sensor objects indexing ``sensor_dofs``."""
    law: Any
    phi_c: sp.csr_matrix | None
    """Deflection modes (n_dof × n_c), or None when no surface has one."""


def scheduled_gain(spec: LawSpec, names: list[str], values: np.ndarray, field: str = "control.law") -> np.ndarray:
    """K_g at the case's value of the scheduling parameter (linear, held at the ends)."""
    sch = spec.schedule
    if sch.parameter not in names:
        raise InvalidInput(f"schedule parameter {sch.parameter!r} is not a variation of this model {names}",
                           field=f"{field}.schedule.parameter")
    G = np.asarray(sch.gains, dtype=float)
    v = float(values[names.index(sch.parameter)])
    x = np.asarray(sch.values, dtype=float)
    j = int(np.clip(np.searchsorted(x, v) - 1, 0, x.size - 2))
    t = float(np.clip((v - x[j]) / (x[j + 1] - x[j]), 0.0, 1.0))
    return (1.0 - t) * G[j] + t * G[j + 1]


def build_law(spec: LawSpec, n_c: int, n_y: int, field: str = "control.law", *, names: list[str] | None = None,
              values: np.ndarray | None = None) -> ControlLaw:
    """The control law; a schedule is evaluated at ``values`` (or at its first point when none are given)."""
    from app.numerics import control as ctl
    from app.numerics.control.blocks import _check_law

    try:
        if spec.schedule is not None:
            G = np.asarray(spec.schedule.gains, dtype=float)
            if G.ndim != 3:
                raise ValueError("schedule.gains: every gain matrix must have the same shape")
            K = G[0] if values is None else scheduled_gain(spec, names, values, field)
            law = ctl.static_law(K)
        elif spec.gain is not None:
            law = ctl.static_law(np.asarray(spec.gain, dtype=float))
        else:
            law = ctl.compensator(*(np.asarray(m, dtype=float) for m in (spec.A_c, spec.B_c, spec.C_c, spec.D_c)))
        _check_law(law, n_c, n_y)
    except ValueError as exc:
        raise InvalidInput(str(exc), field=field) from None
    return law


def resolve_control(spec: ControlSpec, n: int, labels: np.ndarray | None, n_control: int) -> ResolvedControl:
    """Validate and build the control system; errors name the field."""
    from app.numerics import control as ctl

    if len(spec.surfaces) != n_control:
        raise InvalidInput(f"{len(spec.surfaces)} surfaces but the aero table has {n_control} control columns",
                           field="control.surfaces")
    acts = []
    for i, a in enumerate(spec.actuators):
        try:
            acts.append(ctl.third_order_actuator(*a.third_order) if a.third_order is not None
                        else ctl.actuator(a.num, a.den))
        except ValueError as exc:
            raise InvalidInput(str(exc), field=f"control.actuators[{i}]") from None
    dofs: list[int] = []
    sensors = []
    for i, s in enumerate(spec.sensors):
        idx = resolve_dofs(s.sites, n, labels, f"control.sensors[{i}].sites")
        rows = []
        for d in idx:
            if d not in dofs:
                dofs.append(d)
            rows.append(dofs.index(d))
        sensors.append(ctl.Sensor(tuple(rows), None if s.weights is None else tuple(s.weights), s.kind))
    law = build_law(spec.law, n_control, len(sensors))
    cols, rows_, vals = [], [], []
    for c, mode in enumerate(spec.surfaces):
        if mode is None:
            continue
        for j, (r, v) in enumerate(zip(mode.sites, mode.values)):
            rows_.append(resolve_dof(r, n, labels, f"control.surfaces[{c}].sites[{j}]"))
            cols.append(c)
            vals.append(float(v))
    if vals and not np.isfinite(vals).all():
        raise InvalidInput("deflection-mode values must be finite", field="control.surfaces")
    phi_c = sp.csr_matrix((vals, (rows_, cols)), shape=(n, n_control)) if vals else None
    return ResolvedControl(acts, dofs, sensors, law, phi_c)


def control_mass_coupling(
    reduced: ReducedModel, rc: ResolvedControl, families: Sequence[VariationFamily], basic_values: np.ndarray, *,
    M: sp.spmatrix | None = None, M_cf: np.ndarray | None = None, chi_b: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``M_cb`` (n_f × n_c, Eq. 11) and the per-family ``phi_b^T dM_p phi_c`` (P × n_f × n_c)."""
    from app.numerics.variations import assemble_variation

    phi_b = np.asarray(reduced.phi_b)
    n_f = phi_b.shape[1]
    n_c = len(rc.actuators)
    P = len(families)
    dMc = np.zeros((P, n_f, n_c))
    if rc.phi_c is None:
        M_cb = np.zeros((n_f, n_c)) if M_cf is None else np.asarray(chi_b).T @ np.asarray(M_cf)
        return M_cb, dMc
    n = phi_b.shape[0]
    _dK, dM_b = assemble_variation(families, basic_values, n) if families else (None, sp.csr_matrix((n, n)))
    Mphic = (dM_b @ rc.phi_c).toarray() if sp.issparse(dM_b) else np.asarray(dM_b @ rc.phi_c)
    if M is not None:
        Mphic = Mphic + (M @ rc.phi_c).toarray()                    # Eq. 7 with Eq. 11's Delta M_b term
    M_cb = phi_b.T @ Mphic
    if M_cf is not None:
        M_cb = M_cb + np.asarray(chi_b).T @ np.asarray(M_cf)          # external M_cf = phi_f^T M phi_c
    for p, fam in enumerate(families):
        if fam.dM is not None:
            dMc[p] = phi_b.T @ (fam.dM @ rc.phi_c).toarray()
    return M_cb, dMc


def sensor_matrix_for(reduced: ReducedModel, rc: ResolvedControl) -> np.ndarray:
    from app.numerics.control import sensor_matrix

    return sensor_matrix(np.asarray(reduced.phi_b)[rc.sensor_dofs], rc.sensors)
