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
from app.services.cache import LRUCache
from app.services.context import Context
from app.services.queries import CachedModel, load_reduced, values_matrix

MAX_SYNC_FLUTTER_POINTS = 400

_units = LRUCache(256)
"""Units of a model's uploads per (tenant, model, build version): plot axes echo them."""


def model_units(ctx: Context, tenant_id: str, model_id: str, entry: CachedModel) -> dict[str, Any]:
    """The units recorded on upload (structure or modal basis, then the aero dataset), with the
    plot quantities derived from them: ``dynamic_pressure``, ``velocity``, ``density``, ``length``, ``time``;
    ``parameters`` maps each variation name to the units of its definition.

    A quantity nobody declared is left out (axes then carry no unit rather
    than a guessed one).
    """
    key = (tenant_id, model_id, entry.build_version)
    hit = _units.get(key)
    if hit is not None:
        return hit
    from app.db.models import AeroDataset, ModalBasis, Model, Structure

    units: dict[str, Any] = {}
    with ctx.db.session() as s:
        row = s.get(Model, model_id)
        defn = (row.definition or {}) if row is not None else {}
        sources = [(Structure, defn.get("structure_id")), (ModalBasis, defn.get("modal_basis_id")),
                   (AeroDataset, (defn.get("aero") or {}).get("dataset_id"))]
        for table, ident in sources:
            upload = s.get(table, ident) if ident else None
            if upload is not None and upload.tenant_id == tenant_id:
                units.update({k: str(v) for k, v in (upload.units or {}).items() if isinstance(v, str) and v})
    length, time, mass, force = (units.get(k) for k in ("length", "time", "mass", "force"))
    derived = {"velocity": f"{length}/{time}" if length and time else None,
               "density": f"{mass}/{length}³" if mass and length else None,
               "dynamic_pressure": f"{force}/{length}²" if force and length else None}
    for k, v in derived.items():
        if v and k not in units:
            units[k] = v
    units["parameters"] = {v["name"]: v["units"] for v in defn.get("variations") or []
                           if v.get("name") and v.get("units")}
    _units.put(key, units)
    return units


def divergence_branch(entry: CachedModel, vals: np.ndarray, damping: str, q_D: float) -> dict[str, Any]:
    """The structural branch of a divergence at ``q_D``: the mode whose static stiffness vanishes.

    At divergence the static aeroelastic stiffness ``GK_ba + q_D Q(0)``
    (Eq. 14 at ``s = 0``, ``Q(0) = A0`` of Eq. 13) is singular; its null
    vector is compared (``GM``-weighted) with the undamped modes of the
    actual case (Eq. 23, ascending frequency, the numbering of the
    root-locus branches) and the best-matching mode is named, 1-based.
    """
    import scipy.linalg as sla

    GM, _GB, GK = _matrices(entry, vals, damping)
    GM, GK = np.asarray(GM[0]), np.asarray(GK[0])
    n = GK.shape[0]
    K_bar = GK + q_D * np.asarray(entry.aero.rfa.A0)[:n, :n]
    xi = np.linalg.svd(K_bar)[2][-1]
    lam, chi = sla.eigh(0.5 * (GK + GK.T), 0.5 * (GM + GM.T))
    corr = np.abs(chi.T @ GM @ xi)
    j = int(np.argmax(corr))
    return {"kind": "structural", "mode": j + 1, "frequency_hz_at_q0": float(np.sqrt(max(lam[j], 0.0))) / (2 * np.pi)}


def _name_divergence(entry: CachedModel, vals: np.ndarray, damping: str, crossings: list[dict[str, Any]]) -> None:
    """Divergence found on a lag-tracked real root is reported on its structural branch."""
    for c in crossings:
        if c["type"] == "divergence" and c["branch"]["kind"] != "structural":
            c["branch"] = divergence_branch(entry, vals, damping, c["dynamic_pressure"])


def _need_aero(entry: CachedModel) -> None:
    if entry.aero is None:
        raise Conflict("this model has no aerodynamics; define it with an 'aero' section", field="model_id")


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
    if body.loop == "open":
        _name_divergence(entry, vals, body.damping, crossings)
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
    }


def root_locus(ctx: Context, tenant_id: str, model_id: str, body: RootLocusQuery) -> dict[str, Any] | bytes:
    from app.numerics.stability import root_locus as rl

    entry = load_reduced(ctx, tenant_id, model_id)
    _need_aero(entry)
    if body.method != "state_space":
        raise InvalidInput("root loci come from the state-space model; use method 'state_space'", field="method")
    vals = values_matrix(entry, variation=body.variation)
    if body.format != "json":
        return _locus_plots(ctx, tenant_id, model_id, entry, body, vals, (body.plot,))[body.plot]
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
    return {
        "model_id": model_id,
        "variation": dict(zip(entry.names, vals[0].tolist())),
        "dynamic_pressure": locus.q.tolist(),
        "velocity": np.broadcast_to(locus.V, locus.q.shape).tolist(),
        "branches": branches,
        "unresolved_steps": int(locus.unresolved_steps),
    }


def _fictitious_dominated(entry: CachedModel, vals: np.ndarray, damping: str) -> set[int]:
    """1-based actual-case modes whose (GM-weighted) content is mostly fictitious-mass basic modes."""
    import scipy.linalg as sla

    fict = list(entry.fictitious_modes)
    if not fict:
        return set()
    GM, _GB, GK = _matrices(entry, vals, damping)
    GM, GK = np.asarray(GM[0]), np.asarray(GK[0])
    _lam, chi = sla.eigh(0.5 * (GK + GK.T), 0.5 * (GM + GM.T))
    share = np.einsum("im,ik,km->m", chi[fict], GM[np.ix_(fict, fict)], chi[fict])
    return {int(m) + 1 for m in np.flatnonzero(share > 0.5)}


def _flight_title(what: str, f: Flight, units: dict[str, str]) -> str:
    from app.plots.figure import amount

    q_u, v_u, r_u = units.get("dynamic_pressure", ""), units.get("velocity", ""), units.get("density", "")
    if f.condition == "nonmatched":
        cond = f"V = {amount(f.velocity, v_u)}, q = {amount(f.q_range[0])} … {amount(f.q_range[1], q_u)}"
    elif f.V_range is not None:
        cond = f"matched, ρ = {amount(f.density, r_u)}, V = {amount(f.V_range[0])} … {amount(f.V_range[1], v_u)}"
    else:
        cond = f"matched, ρ = {amount(f.density, r_u)}, q = {amount(f.q_range[0])} … {amount(f.q_range[1], q_u)}"
    return f"{what}, {cond}"


def locus_plots(ctx: Context, tenant_id: str, model_id: str, body: RootLocusQuery,
                kinds: tuple[str, ...] = ("root_locus", "vg")) -> dict[str, bytes]:
    """Several plots (``"root_locus"``, ``"vg"``) of one root-locus query from a single stability search."""
    entry = load_reduced(ctx, tenant_id, model_id)
    _need_aero(entry)
    if body.method != "state_space":
        raise InvalidInput("root loci come from the state-space model; use method 'state_space'", field="method")
    return _locus_plots(ctx, tenant_id, model_id, entry, body, values_matrix(entry, variation=body.variation), kinds)


def _locus_plots(ctx: Context, tenant_id: str, model_id: str, entry: CachedModel, body: RootLocusQuery,
                 vals: np.ndarray, kinds: tuple[str, ...]) -> dict[str, bytes]:
    """Root-locus and V-g/V-f plots of the query, with its flutter and divergence crossings marked.

    Branches drawn: the structural modes of ``body.modes`` (default all but
    the fictitious-mass-dominated ones unless ``include_fictitious``), lag
    branches with ``include_lags``; the view is limited to ``omega_max``.
    """
    from app import plots
    from app.plots.figure import quantity

    units = model_units(ctx, tenant_id, model_id, entry)
    q_u, v_u = units.get("dynamic_pressure", ""), units.get("velocity", "")
    res = _solve_flutter(entry, body, vals)
    locus = res.root_locus
    crossings = [crossing_out(c) for c in res.crossings]
    if body.loop == "open":
        _name_divergence(entry, vals, body.damping, crossings)
    hidden = set() if body.include_fictitious or body.modes is not None else _fictitious_dominated(
        entry, vals, body.damping)
    idx = [i for i, br in enumerate(locus.branches)
           if (br.kind == "structural" and br.upper and br.mode not in hidden
               and (body.modes is None or br.mode in body.modes))
           or (body.include_lags and br.kind != "structural")]
    if not idx:
        raise InvalidInput(f"modes: no branch of modes {body.modes} in this model", field="modes")
    labels = [str(locus.branches[i].mode) if locus.branches[i].kind == "structural" else locus.branches[i].kind
              for i in idx]
    flutter = [c for c in crossings if c["type"] == "flutter" and c["direction"] == "destabilizing"]
    diverge = [c for c in crossings if c["type"] == "divergence" and c["direction"] == "destabilizing"]

    def mode_of(c: dict[str, Any]) -> str | None:
        return None if c["branch"]["mode"] is None else f"mode {c['branch']['mode']}"

    out: dict[str, bytes] = {}
    if "root_locus" in kinds:
        out["root_locus"] = plots.root_locus_plot(
            locus.q, locus.roots[:, idx], branch_labels=labels, symbol_every=body.symbol_every, q_unit=q_u,
            flutter=[(c["dynamic_pressure"], c["omega_rad_s"], mode_of(c)) for c in flutter],
            divergence=[(c["dynamic_pressure"], mode_of(c)) for c in diverge], omega_max=body.omega_max,
            title=_flight_title("Root locus (Eq. 14)", body.flight, units), fmt=body.format)
    if "vg" not in kinds:
        return out
    use_V = body.x_axis == "V" or (body.x_axis == "auto" and body.flight.condition == "matched")
    V = np.broadcast_to(np.asarray(locus.V, dtype=float), locus.q.shape)
    if use_V and not np.all(np.diff(V) > 0):
        raise InvalidInput("x_axis: V is fixed in nonmatched flight; plot against q", field="x_axis")
    x, key, xlabel = (V, "velocity", quantity("V", v_u)) if use_V else (locus.q, "dynamic_pressure", quantity("q", q_u))
    roots = locus.roots[:, idx]
    f_hz = locus.freq_hz[:, idx]
    if body.omega_max is not None:
        f_hz = np.where(np.abs(roots.imag) <= body.omega_max, f_hz, np.nan)
        shown = np.flatnonzero(np.isfinite(f_hz).any(axis=0))   # branches that enter the window
        if shown.size:
            roots, f_hz, idx, labels = roots[:, shown], f_hz[:, shown], [idx[i] for i in shown], [labels[i] for i in shown]
    if body.damping_measure == "g":
        with np.errstate(divide="ignore", invalid="ignore"):
            damp = np.where(np.abs(roots.imag) > 0, 2.0 * roots.real / np.abs(roots.imag), np.nan)
        dlabel, side = "g = 2 Re(s)/|Im(s)| (NASTRAN, + unstable)", "above"
    else:
        damp, dlabel, side = locus.damping[:, idx], "damping ratio ζ = −Re(s)/|s|", "below"
    damp = np.where(np.isnan(f_hz), np.nan, damp)
    out["vg"] = plots.vg_plot(
        x, f_hz, damp, xlabel=xlabel, branch_labels=[f"mode {lab}" if lab.isdigit() else lab for lab in labels],
        crossings=[(c[key], c["frequency_hz"], f"flutter {c[key]:.4g}") for c in flutter],
        divergence=[(c[key], f"divergence {c[key]:.4g}") for c in diverge],
        damping_label=dlabel, unstable=side, title=_flight_title("V-g and V-f", body.flight, units),
        fmt=body.format)
    return out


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
                           "all_parameters": entry.names, "units": model_units(ctx, tenant_id, model_id, entry)}
    if body.frequencies:
        sol = entry.solve(vals)
        m = sol.omega_a.shape[1] if body.n_modes is None else min(body.n_modes, sol.omega_a.shape[1])
        out["frequency_hz"] = (np.asarray(sol.omega_a)[:, :m] / (2 * np.pi)).tolist()
        out["flagged"] = np.asarray(sol.flagged)[:, :m].tolist()
    if body.flutter is not None:
        _need_aero(entry)
        out.update(_sweep_flutter(entry, body.flutter, vals, progress, workers=ctx.settings.sweep_threads or None))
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


def _log_spaced(v: np.ndarray) -> bool:
    """Positive values spaced evenly in log (not in linear), or spanning more than a factor 20."""
    v = np.asarray(v, dtype=float)
    if v.size < 2 or not np.all(v > 0):
        return False
    if v.max() / v.min() > 20:
        return True
    if v.size < 3:
        return False
    d_lin, d_log = np.diff(v), np.diff(np.log(v))
    geometric = np.ptp(d_log) <= 1e-4 * np.abs(d_log).max()
    arithmetic = np.ptp(d_lin) <= 1e-4 * np.abs(d_lin).max()
    return bool(geometric and not arithmetic)


def _floats(values: list | None) -> np.ndarray:
    return np.array([np.nan if x is None else x for x in values or []], dtype=float)


def sweep_plot(result: dict[str, Any], fmt: str) -> bytes:
    """The plot of a sweep result: flutter (and divergence) boundary, natural frequencies, or a 2-D map.

    Units echo those recorded on upload (``result["units"]``); a parameter
    whose values are log-spaced (or span more than a factor 20) gets a
    logarithmic axis.
    """
    from app import plots
    from app.plots.figure import quantity

    names = result["parameters"]
    units = result.get("units") or {}
    q_u = units.get("dynamic_pressure", "")
    labels = [quantity(n, (units.get("parameters") or {}).get(n, "")) for n in names]
    idx = [result["all_parameters"].index(n) for n in names]
    vals = np.asarray(result["values"], dtype=float)
    shape = tuple(result["shape"])
    has_fl = "flutter_dynamic_pressure" in result
    qf = _floats(result.get("flutter_dynamic_pressure"))
    qd = _floats(result.get("divergence_dynamic_pressure")) if has_fl else None
    freqs = np.asarray(result["frequency_hz"], dtype=float) if result.get("frequency_hz") else None
    if len(names) == 1:
        p = vals[:, idx[0]]
        log_x = _log_spaced(p)
        if has_fl:
            return plots.flutter_boundary_plot(p, qf, omega_F_hz=_floats(result["flutter_frequency_hz"]), q_D=qd,
                                               flutter_mode=result.get("flutter_mode"), natural_hz=freqs,
                                               parameter_name=labels[0], log_x=log_x, q_unit=q_u, fmt=fmt)
        return plots.frequencies_vs_parameter_plot(p, freqs, parameter_name=labels[0], log_x=log_x, fmt=fmt)
    p1 = vals[:, idx[0]].reshape(shape)[:, 0]
    p2 = vals[:, idx[1]].reshape(shape)[0, :]
    div = None
    if has_fl:
        Z, zl, div = qf.reshape(shape), quantity("flutter q_F", q_u), qd.reshape(shape)
    else:
        Z, zl = freqs[:, 0].reshape(shape), quantity("f1", "Hz")
    return plots.sweep_2d_plot(p1, p2, Z, names=labels, zlabel=zl, log_x=_log_spaced(p1), log_y=_log_spaced(p2),
                               divergence=div, fmt=fmt)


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
        return plots.bode_plot(omega, np.stack([H[:, i, j] for i, j in cols], axis=1), labels=labels,
                               loop=L if margins is not None else None, margins=margins, fmt=body.format)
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
        from app.plots.figure import quantity

        units = model_units(ctx, tenant_id, model_id, entry)
        return plots.time_history_plot(t, [y, delta], labels=[names_y, [f"delta{i + 1}" for i in range(n_c)]],
                                       ylabels=[_sensor_label(entry, units),
                                                quantity("deflections δ", units.get("angle", ""))],
                                       t_unit=units.get("time", "s"), fmt=body.format)
    return {"variation": dict(zip(entry.names, vals[0].tolist())), "loop": body.loop, "t": t,
            "outputs": names_y, "y": np.ascontiguousarray(y), "deflections": np.ascontiguousarray(delta)}


def _sensor_label(entry: CachedModel, units: dict[str, Any]) -> str:
    """Ordinate of the sensor panel: the unit of the sensors' kind when they share one (Eq. 10 rows)."""
    from app.plots.figure import quantity

    kinds = {s.kind for s in _sensor_specs(entry)}
    if len(kinds) != 1:
        return "sensors"
    kind = kinds.pop()
    length, time = units.get("length"), units.get("time")
    unit = {"displacement": length or "", "velocity": f"{length}/{time}" if length and time else "",
            "acceleration": f"{length}/{time}²" if length and time else ""}[kind]
    return quantity(f"sensors ({kind})", unit)


def _sensor_specs(entry: CachedModel):  # noqa: ANN202
    from app.schemas.models import ControlSpec

    return ControlSpec.model_validate(entry.definition_control).sensors


def _f(x) -> float | None:  # noqa: ANN001
    return None if x is None or not np.isfinite(x) else float(x)
