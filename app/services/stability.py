"""Stability queries on a cached model: flutter, root loci, state-space export, sweeps.

Every query reuses the basic system's single rational approximation
(Eq. 13) with the actual case's ``GM_ba``, ``GK_ba`` (Eqs. 16-17) and
``GB_ba`` (Eq. 21) in Eq. 14.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from app.errors import Conflict, InvalidInput, PayloadTooLarge
from app.schemas.stability import (
    Flight,
    FlutterQuery,
    FrequencyResponseQuery,
    RootLocusQuery,
    StateSpaceQuery,
    SweepQuery,
    TimeResponseQuery,
)
from app.services.context import Context
from app.services.queries import CachedModel, load_reduced, values_matrix

MAX_SYNC_FLUTTER_POINTS = 400


def _need_aero(entry: CachedModel) -> None:
    if entry.aero is None:
        raise Conflict("this model has no aerodynamics; define it with an 'aero' section", field="model_id")


def rfa_warnings(entry: CachedModel) -> list[str]:
    """Warnings every stability answer of the model carries (an automatic RFA that missed its tolerance)."""
    w = getattr(entry.aero, "warning", "") if entry.aero is not None else ""
    return [w] if w else []


def _flight_kwargs(f: Flight) -> dict[str, Any]:
    kw: dict[str, Any] = {"condition": f.condition}
    if f.n_points is not None:
        kw["n_points"] = f.n_points
    if f.condition == "nonmatched":
        kw.update(q_range=tuple(f.q_range), V=f.velocity)
    else:
        kw.update(rho=f.density)
        if f.q_range is not None:
            kw["q_range"] = tuple(f.q_range)
        else:
            kw["V_range"] = tuple(f.V_range)
    return kw


def _matrices(entry: CachedModel, vals: np.ndarray, damping: str):  # noqa: ANN202
    from app.numerics.aeroelastic import structural_matrices

    sol = entry.solve(vals)
    return structural_matrices(sol, np.asarray(entry.reduced.GB_b), damping)


def crossing_out(c, branch_hz: bool = True) -> dict[str, Any]:  # noqa: ANN001
    part = np.asarray(c.participation, dtype=float)
    top = np.argsort(part)[::-1][: min(4, part.size)]
    return {
        "type": c.kind,
        "direction": c.direction,
        "dynamic_pressure": float(c.q),
        "velocity": float(c.V),
        "density": None if c.rho is None else float(c.rho),
        "omega_rad_s": float(c.omega),
        "frequency_hz": float(c.freq_hz),
        "reduced_frequency": float(c.k),
        "eigenvalue": [float(np.real(c.eigenvalue)), float(np.imag(c.eigenvalue))],
        "slope": None if not np.isfinite(c.slope) else float(c.slope),
        "branch": {
            "kind": c.branch_kind,
            "mode": None if c.mode is None else int(c.mode),
            "frequency_hz_at_q0": float(c.branch_omega0) / (2 * np.pi),
        },
        "participation": part.tolist(),
        "main_participants": [int(i) + 1 for i in top if part[i] > 0.1],
        "valid": bool(c.valid),
        "method": c.method,
        "q_rtol": float(c.q_rtol),
    }


def _system(entry: CachedModel, vals: np.ndarray, damping: str):  # noqa: ANN202
    """Eq. 14 of one actual case: GM_ba, GB_ba (or GB_b), GK_ba with the basic system's RFA."""
    from app.numerics.statespace import AeroelasticSystem

    aero = entry.aero
    GM, GB, GK = _matrices(entry, vals, damping)
    return AeroelasticSystem.from_rfa(GM[0], GB[0], GK[0], aero.rfa, aero.b, k_range=aero.k_range)


def _need_control(entry: CachedModel) -> None:
    if entry.control is None:
        raise Conflict("this model has no control system; define it with a 'control' section", field="loop")


def _law(entry: CachedModel, spec, values: np.ndarray | None = None):  # noqa: ANN001, ANN202
    """The query's law, or the model's; a gain schedule is evaluated at the case's values."""
    from app.schemas.models import LawSpec
    from app.services.control import build_law

    _need_control(entry)
    field = "law"
    if spec is None:
        spec, field = LawSpec.model_validate(entry.definition_control["law"]), "control.law"
        if spec.schedule is None:
            return entry.control.law
    return build_law(spec, len(entry.control.actuators), entry.C_s.shape[0], field=field, names=entry.names,
                     values=values if values is not None else entry.basic)


def _sweep_laws(entry: CachedModel, spec, vals: np.ndarray):  # noqa: ANN001, ANN202
    """One law for the whole sweep, or one per point when the law is scheduled on variation values."""
    from app.schemas.models import LawSpec

    _need_control(entry)
    sched = spec if spec is not None else LawSpec.model_validate(entry.definition_control["law"])
    if sched.schedule is None:
        return _law(entry, spec)
    return [_law(entry, spec, v) for v in vals]


def _solve_flutter(entry: CachedModel, body: FlutterQuery, vals: np.ndarray):  # noqa: ANN202
    from app.numerics.control import closed_loop_flutter
    from app.numerics.stability import flutter_search, pk_flutter

    aero = entry.aero
    kw = _flight_kwargs(body.flight)
    if body.loop == "closed" and body.method == "pk":
        raise InvalidInput("closed-loop flutter comes from the state-space model; use method 'state_space'", field="method")
    try:
        if body.method == "pk":
            GM, GB, GK = _matrices(entry, vals, body.damping)
            return pk_flutter(GM[0], GB[0], GK[0], aero.k, aero.Q_b, aero.b, q_rtol=body.q_rtol, **kw)
        system = _system(entry, vals, body.damping)
        if body.loop == "closed":
            law = _law(entry, body.law, vals[0])
            return closed_loop_flutter(system, entry.control.actuators, entry.C_s, law, q_rtol=body.q_rtol,
                                       M_cb=entry.control_mass(vals[0]), **kw)
        return flutter_search(system, q_rtol=body.q_rtol, **kw)
    except ValueError as exc:
        raise InvalidInput(str(exc), field="flight") from None


def flutter(ctx: Context, tenant_id: str, model_id: str, body: FlutterQuery) -> dict[str, Any]:
    entry = load_reduced(ctx, tenant_id, model_id)
    _need_aero(entry)
    vals = values_matrix(entry, variation=body.variation)
    res = _solve_flutter(entry, body, vals)
    crossings = [crossing_out(c) for c in res.crossings]
    first_f = next((c for c in crossings if c["type"] == "flutter" and c["direction"] == "destabilizing"), None)
    first_d = next((c for c in crossings if c["type"] == "divergence" and c["direction"] == "destabilizing"), None)
    return {
        "model_id": model_id,
        "build_version": entry.build_version,
        "variation": dict(zip(entry.names, vals[0].tolist())),
        "method": body.method,
        "loop": body.loop,
        "damping": body.damping,
        "flight": body.flight.model_dump(),
        "flutter": first_f,
        "divergence": first_d,
        "crossings": crossings,
        "spurious": [crossing_out(c) for c in res.spurious],
        "k_range": list(entry.aero.k_range),
        "warnings": rfa_warnings(entry),
    }


def root_locus(ctx: Context, tenant_id: str, model_id: str, body: RootLocusQuery) -> dict[str, Any] | bytes:
    from app.numerics.stability import root_locus as rl

    entry = load_reduced(ctx, tenant_id, model_id)
    _need_aero(entry)
    if body.method != "state_space":
        raise InvalidInput("root loci come from the state-space model; use method 'state_space'", field="method")
    vals = values_matrix(entry, variation=body.variation)
    try:
        if body.loop == "closed":
            locus = _solve_flutter(entry, body, vals).root_locus
        else:
            locus = rl(_system(entry, vals, body.damping), **_flight_kwargs(body.flight))
    except ValueError as exc:
        raise InvalidInput(str(exc), field="flight") from None
    idx = [i for i, br in enumerate(locus.branches)
           if (br.kind == "structural" and getattr(br, "upper", True)) or (body.include_lags and br.kind != "structural")]
    branches = []
    for i in idx:
        br = locus.branches[i]
        branches.append({
            "kind": br.kind,
            "mode": br.mode,
            "re": locus.re[:, i].tolist(),
            "im": locus.im[:, i].tolist(),
            "frequency_hz": locus.freq_hz[:, i].tolist(),
            "damping_ratio": locus.damping[:, i].tolist(),
        })
    if body.format == "json":
        return {
            "model_id": model_id,
            "variation": dict(zip(entry.names, vals[0].tolist())),
            "dynamic_pressure": locus.q.tolist(),
            "velocity": np.broadcast_to(locus.V, locus.q.shape).tolist(),
            "branches": branches,
            "unresolved_steps": int(locus.unresolved_steps),
            "warnings": rfa_warnings(entry),
        }
    from app import plots

    labels = [str(b["mode"]) if b["mode"] is not None else "lag" for b in branches]
    if body.plot == "root_locus":
        return plots.root_locus_plot(locus.q, locus.roots[:, idx], branch_labels=labels, symbol_every=body.symbol_every,
                                     fmt=body.format)
    return plots.vg_plot(locus.q, locus.freq_hz[:, idx], locus.damping[:, idx], xlabel="q", branch_labels=labels,
                         fmt=body.format)


def state_space(ctx: Context, tenant_id: str, model_id: str, body: StateSpaceQuery) -> dict[str, Any] | bytes:
    from app.numerics.statespace import aeroelastic_state_matrix, input_matrices

    entry = load_reduced(ctx, tenant_id, model_id)
    _need_aero(entry)
    vals = values_matrix(entry, variation=body.variation)
    if body.loop != "none":
        return _state_space_loop(entry, body, vals)
    GM, GB, GK = _matrices(entry, vals, body.damping)
    r = entry.aero.rfa
    A = aeroelastic_state_matrix(GM[0], GB[0], GK[0], r.A0, r.A1, r.A2, r.D, r.E, r.R, body.dynamic_pressure, body.velocity, entry.aero.b)
    A = np.asarray(A).reshape(A.shape[-2:])
    n = GM.shape[-1]
    out: dict[str, np.ndarray] = {"A": A}
    if r.A0.shape[1] > n:
        B = input_matrices(GM[0], r.A0, r.A1, r.A2, r.D, r.E, r.R, body.dynamic_pressure, body.velocity, entry.aero.b)
        out["B"] = np.asarray(B).reshape(np.asarray(B).shape[-2:])
    states = [f"xi_{i + 1}" for i in range(n)] + [f"xidot_{i + 1}" for i in range(n)] + [f"xa_{i + 1}" for i in range(r.R.size)]
    if body.format == "npz":
        buf = io.BytesIO()
        np.savez(buf, **out, states=np.array(states))
        return buf.getvalue()
    return {
        "model_id": model_id,
        "variation": dict(zip(entry.names, vals[0].tolist())),
        "dynamic_pressure": body.dynamic_pressure,
        "velocity": body.velocity,
        "states": states,
        "inputs": "[u, u', u''] for the control/gust columns" if "B" in out else None,
        **{k: v for k, v in out.items()},
        "warnings": rfa_warnings(entry),
    }


def sweep_grid(entry: CachedModel, body: SweepQuery) -> tuple[list[str], np.ndarray, tuple[int, ...]]:
    names = list(body.parameters)
    index = {n: i for i, n in enumerate(entry.names)}
    unknown = [n for n in list(names) + list(body.fixed) if n not in index]
    if unknown:
        raise InvalidInput(f"unknown variation name(s) {unknown}; this model has {entry.names}", field="parameters")
    grids = [np.asarray(body.parameters[n], dtype=float) for n in names]
    if any(not np.isfinite(g).all() for g in grids):
        raise InvalidInput("grid values must be finite", field="parameters")
    mesh = np.meshgrid(*grids, indexing="ij")
    shape = mesh[0].shape
    vals = np.tile(entry.basic, (mesh[0].size, 1))
    for n, v in body.fixed.items():
        vals[:, index[n]] = v
    for n, m in zip(names, mesh):
        vals[:, index[n]] = m.ravel()
    return names, vals, shape


def sweep(ctx: Context, tenant_id: str, model_id: str, body: SweepQuery, *, synchronous: bool = True,
          progress=None) -> dict[str, Any]:  # noqa: ANN001
    """Frequencies and flutter over a one- or two-parameter grid, vectorized over points."""
    entry = load_reduced(ctx, tenant_id, model_id)
    names, vals, shape = sweep_grid(entry, body)
    n_pts = vals.shape[0]
    if synchronous:
        limit = MAX_SYNC_FLUTTER_POINTS if body.flutter is not None else ctx.settings.max_batch
        if n_pts > limit:
            raise PayloadTooLarge(
                f"{n_pts} sweep points exceed the synchronous limit of {limit}; "
                f"submit it as a job with POST /v1/models/{model_id}/sweep-jobs",
                field="parameters",
                extra={"limit": limit, "job_endpoint": f"/v1/models/{model_id}/sweep-jobs"},
            )
    out: dict[str, Any] = {"model_id": model_id, "parameters": names, "shape": list(shape), "values": vals.tolist(),
                           "all_parameters": entry.names}
    if body.frequencies:
        sol = entry.solve(vals)
        m = sol.omega_a.shape[1] if body.n_modes is None else min(body.n_modes, sol.omega_a.shape[1])
        out["frequency_hz"] = (np.asarray(sol.omega_a)[:, :m] / (2 * np.pi)).tolist()
        out["flagged"] = np.asarray(sol.flagged)[:, :m].tolist()
    if body.flutter is not None:
        _need_aero(entry)
        out.update(_sweep_flutter(entry, body.flutter, vals, progress, workers=ctx.settings.sweep_threads or None))
        out["warnings"] = rfa_warnings(entry)
    return out


def _sweep_flutter(entry: CachedModel, fq: FlutterQuery, vals: np.ndarray, progress=None,  # noqa: ANN001
                   workers: int | None = None) -> dict[str, Any]:
    from app.numerics import stability as fl

    aero = entry.aero
    GM, GB, GK = _matrices(entry, vals, fq.damping)
    kw = _flight_kwargs(fq.flight)
    n = vals.shape[0]
    q_F = np.full(n, np.nan)
    w_F = np.full(n, np.nan)
    q_D = np.full(n, np.nan)
    mode = np.full(n, -1)
    if fq.method == "state_space":
        r = aero.rfa
        try:
            if fq.loop == "open":
                res = fl.flutter_sweep(GM, GB, GK, r.A0, r.A1, r.A2, r.D, r.E, r.R, aero.b, k_range=aero.k_range,
                                       q_rtol=fq.q_rtol, workers=workers, **kw)
            else:
                from app.numerics.control import closed_loop_flutter_sweep

                res = closed_loop_flutter_sweep(
                    GM, GB, GK, r.A0, r.A1, r.A2, r.D, r.E, r.R, aero.b, entry.control.actuators, entry.C_s,
                    _sweep_laws(entry, fq.law, vals), M_cb=entry.control_mass_batch(vals), k_range=aero.k_range,
                    q_rtol=fq.q_rtol, workers=workers, **kw)
        except ValueError as exc:
            raise InvalidInput(str(exc), field="flutter.flight") from None
        q_F, w_F, q_D = np.asarray(res.q_F), np.asarray(res.omega_F), np.asarray(res.q_D)
        mode = np.asarray(res.mode)
    else:
        for i in range(n):
            one = FlutterQuery(variation={}, flight=fq.flight, method=fq.method, damping=fq.damping, q_rtol=fq.q_rtol,
                               loop=fq.loop, law=fq.law)
            r1 = _solve_flutter(entry, one, vals[i : i + 1])
            f = next((c for c in r1.crossings if c.kind == "flutter" and c.direction == "destabilizing"), None)
            d = next((c for c in r1.crossings if c.kind == "divergence" and c.direction == "destabilizing"), None)
            if f is not None:
                q_F[i], w_F[i], mode[i] = f.q, f.omega, f.mode if f.mode is not None else -1
            if d is not None:
                q_D[i] = d.q
            if progress is not None and i % 10 == 0:
                progress("sweep", 5.0 + 90.0 * i / n)
    nan = lambda a: [None if not np.isfinite(x) else float(x) for x in a]  # noqa: E731
    return {
        "flutter_dynamic_pressure": nan(q_F),
        "flutter_frequency_hz": nan(w_F / (2 * np.pi)),
        "flutter_mode": [int(x) if x >= 0 else None for x in mode],
        "divergence_dynamic_pressure": nan(q_D),
    }


def sweep_csv(result: dict[str, Any]) -> bytes:
    """One row per grid point: parameter values, frequencies, flutter and divergence."""
    names = result["all_parameters"]
    cols = list(names)
    freqs = result.get("frequency_hz")
    if freqs:
        cols += [f"f{i + 1}_hz" for i in range(len(freqs[0]))]
    has_fl = "flutter_dynamic_pressure" in result
    if has_fl:
        cols += ["flutter_q", "flutter_frequency_hz", "flutter_mode", "divergence_q"]
    lines = [",".join(cols)]
    fmt = lambda x: "" if x is None else repr(float(x)) if not isinstance(x, int) else str(x)  # noqa: E731
    for i, row in enumerate(result["values"]):
        cells = [fmt(v) for v in row]
        if freqs:
            cells += [fmt(v) for v in freqs[i]]
        if has_fl:
            cells += [fmt(result["flutter_dynamic_pressure"][i]), fmt(result["flutter_frequency_hz"][i]),
                      fmt(result["flutter_mode"][i]), fmt(result["divergence_dynamic_pressure"][i])]
        lines.append(",".join(cells))
    return ("\n".join(lines) + "\n").encode()


def sweep_plot(result: dict[str, Any], fmt: str) -> bytes:
    from app import plots

    names = result["parameters"]
    idx = [result["all_parameters"].index(n) for n in names]
    vals = np.asarray(result["values"], dtype=float)
    shape = tuple(result["shape"])
    has_fl = "flutter_dynamic_pressure" in result
    qf = np.array([np.nan if x is None else x for x in result.get("flutter_dynamic_pressure", [])], dtype=float)
    if len(names) == 1:
        p = vals[:, idx[0]]
        # Stiffness studies span decades (the paper's -97 %...+2000 %): log axis when positive and wide.
        log_x = bool((p > 0).all() and p.max() / p.min() > 20)
        if has_fl:
            wf = np.array([np.nan if x is None else x for x in result["flutter_frequency_hz"]], dtype=float)
            return plots.flutter_boundary_plot(p, qf, omega_F_hz=wf, parameter_name=names[0], log_x=log_x, fmt=fmt)
        return plots.frequencies_vs_parameter_plot(p, np.asarray(result["frequency_hz"]), parameter_name=names[0],
                                                   log_x=log_x, fmt=fmt)
    p1 = vals[:, idx[0]].reshape(shape)[:, 0]
    p2 = vals[:, idx[1]].reshape(shape)[0, :]
    if has_fl:
        Z, zl = qf.reshape(shape), "flutter q"
    else:
        Z, zl = np.asarray(result["frequency_hz"])[:, 0].reshape(shape), "f1 (Hz)"
    return plots.sweep_2d_plot(p1, p2, Z, names=names, zlabel=zl, fmt=fmt)


def _state_space_loop(entry: CachedModel, body: StateSpaceQuery, vals: np.ndarray) -> dict[str, Any] | bytes:
    """(A, B, C, D) with actuators: commands (and gusts) to sensors, open or closed."""
    from app.numerics import control as ctl

    _need_control(entry)
    system = _system(entry, vals, body.damping)
    try:
        if body.loop == "open":
            A, B, C, D = ctl.open_loop_system(system, body.dynamic_pressure, body.velocity, entry.control.actuators,
                                              entry.C_s, M_cb=entry.control_mass(vals[0]))
        else:
            A, B, C, D = ctl.closed_loop_system(system, body.dynamic_pressure, body.velocity, entry.control.actuators,
                                                entry.C_s, _law(entry, body.law, vals[0]), M_cb=entry.control_mass(vals[0]))
    except ValueError as exc:
        raise InvalidInput(str(exc), field="law") from None
    out = {"A": A, "B": B, "C": C, "D": D}
    if body.format == "npz":
        buf = io.BytesIO()
        np.savez(buf, **out)
        return buf.getvalue()
    return {"variation": dict(zip(entry.names, vals[0].tolist())), "loop": body.loop,
            "dynamic_pressure": body.dynamic_pressure, "velocity": body.velocity,
            "inputs": "[delta_c or r (n_c); w_g, w_g', w_g'' per gust column]", "outputs": "sensors",
            **{k: np.ascontiguousarray(v) for k, v in out.items()}}


def frequency_response(ctx: Context, tenant_id: str, model_id: str, body: FrequencyResponseQuery) -> dict[str, Any] | bytes:
    """Open-loop responses from actuator commands (and gusts) to sensors; loop margins for single loops."""
    from app.numerics import control as ctl

    entry = load_reduced(ctx, tenant_id, model_id)
    _need_aero(entry)
    _need_control(entry)
    vals = values_matrix(entry, variation=body.variation)
    system = _system(entry, vals, body.damping)
    omega = np.geomspace(body.omega_range[0], body.omega_range[1], body.n_points)
    M_c = entry.control_mass(vals[0])
    acts = entry.control.actuators
    try:
        A, B, C, D = ctl.open_loop_system(system, body.dynamic_pressure, body.velocity, acts, entry.C_s, M_cb=M_c)
        H = ctl.frequency_response(A, B, C, D, omega)
        margins = None
        n_c, n_y = len(acts), entry.C_s.shape[0]
        if n_c == 1 or n_y == 1:
            law = _law(entry, body.law, vals[0])
            L = ctl.loop_transfer(system, body.dynamic_pressure, body.velocity, acts, entry.C_s, law, omega, M_cb=M_c)
            m = ctl.loop_margins(omega, L)
            margins = {"gain_margin_db": _f(m.gain_margin_db), "phase_margin_deg": _f(m.phase_margin_deg),
                       "phase_crossover_rad_s": _f(m.phase_crossover), "gain_crossover_rad_s": _f(m.gain_crossover)}
    except ValueError as exc:
        raise InvalidInput(str(exc), field="law") from None
    names_y = [s.name or f"y{i + 1}" for i, s in enumerate(_sensor_specs(entry))]
    n_u = H.shape[2]
    names_u = [f"delta_c{i + 1}" for i in range(len(acts))] + [f"gust{(j // 3) + 1}{chr(39) * (j % 3)}"
                                                              for j in range(n_u - len(acts))]
    if body.format != "json":
        from app import plots

        cols = [(i, j) for i in range(H.shape[1]) for j in range(len(acts))]
        labels = [f"{names_y[i]}/{names_u[j]}" for i, j in cols]
        return plots.bode_plot(omega, np.stack([H[:, i, j] for i, j in cols], axis=1), labels=labels, fmt=body.format)
    return {"variation": dict(zip(entry.names, vals[0].tolist())), "omega_rad_s": omega, "outputs": names_y,
            "inputs": names_u, "magnitude_db": np.ascontiguousarray(20 * np.log10(np.maximum(np.abs(H), 1e-300))),
            "phase_deg": np.ascontiguousarray(np.degrees(np.unwrap(np.angle(H), axis=0))),
            "real": np.ascontiguousarray(H.real), "imag": np.ascontiguousarray(H.imag), "margins": margins}


def time_response(ctx: Context, tenant_id: str, model_id: str, body: TimeResponseQuery) -> dict[str, Any] | bytes:
    """Sensor outputs and surface deflections after a command step or a 1 − cos gust (scipy.signal.lsim)."""
    from app.numerics import control as ctl
    from app.numerics.control.blocks import _stack_actuators

    entry = load_reduced(ctx, tenant_id, model_id)
    _need_aero(entry)
    _need_control(entry)
    vals = values_matrix(entry, variation=body.variation)
    system = _system(entry, vals, body.damping)
    acts = entry.control.actuators
    n_c = len(acts)
    M_c = entry.control_mass(vals[0])
    try:
        if body.loop == "open":
            A, B, C, D = ctl.open_loop_system(system, body.dynamic_pressure, body.velocity, acts, entry.C_s, M_cb=M_c)
        else:
            A, B, C, D = ctl.closed_loop_system(system, body.dynamic_pressure, body.velocity, acts, entry.C_s,
                                                _law(entry, body.law, vals[0]), M_cb=M_c)
    except ValueError as exc:
        raise InvalidInput(str(exc), field="law") from None
    t = np.linspace(0.0, body.t_end, body.n_steps)
    u = np.zeros((t.size, B.shape[1]))
    inp = body.input
    if inp.type == "step":
        if inp.surface >= n_c:
            raise InvalidInput(f"surface {inp.surface} out of range (0..{n_c - 1})", field="input.surface")
        u[t >= inp.t0, inp.surface] = inp.amplitude
    else:
        if B.shape[1] < n_c + 3:
            raise InvalidInput("this model's aero table has no gust column", field="input.type")
        if inp.duration is None:
            raise InvalidInput("a gust needs its duration (s)", field="input.duration")
        u[:, n_c:n_c + 3] = ctl.discrete_gust(t, amplitude=inp.amplitude, duration=inp.duration, t0=inp.t0)
    y, x = ctl.time_response(A, B, C, D, t, u)
    n = system.n
    m = system.m
    _acts, _A_a, _B_a, C_a, _D_a = _stack_actuators(acts)
    x_act = x[:, 2 * n + m: 2 * n + m + C_a.shape[1]]
    delta = x_act @ C_a[:n_c].T
    names_y = [s.name or f"y{i + 1}" for i, s in enumerate(_sensor_specs(entry))]
    if body.format != "json":
        from app import plots

        return plots.time_history_plot(t, [y, delta], labels=[names_y, [f"delta{i + 1}" for i in range(n_c)]],
                                       ylabels=["sensors", "deflections"], fmt=body.format)
    return {"variation": dict(zip(entry.names, vals[0].tolist())), "loop": body.loop, "t": t,
            "outputs": names_y, "y": np.ascontiguousarray(y), "deflections": np.ascontiguousarray(delta)}


def _sensor_specs(entry: CachedModel):  # noqa: ANN202
    from app.schemas.models import ControlSpec

    return ControlSpec.model_validate(entry.definition_control).sensors


def _f(x) -> float | None:  # noqa: ANN001
    return None if x is None or not np.isfinite(x) else float(x)
