"""Stability queries on a cached model: flutter, root loci, state-space export, sweeps.

Every query reuses the basic system's single rational approximation
(Eq. 13) with the actual case's ``GM_ba``, ``GK_ba`` (Eqs. 16-17) and
``GB_ba`` (Eq. 21) in Eq. 14.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import re
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from app.errors import Conflict, InvalidInput, PayloadTooLarge, invalid_numerics
from app.numerics.stability.search import _N_POINTS_LOCUS
from app.schemas.stability import (
    Flight,
    FlutterQuery,
    FrequencyResponseQuery,
    RootLocusQuery,
    StateSpaceQuery,
    SweepQuery,
    TimeResponseQuery,
)
from app.services import query_costs
from app.services.context import Context
from app.services.queries import (
    CachedModel,
    check_values,
    load_reduced,
    solve_checked,
    solve_frequencies,
    values_matrix,
)

if TYPE_CHECKING:
    from app.numerics.control.blocks import ControlLaw
    from app.numerics.stability import Crossing, FlutterResult, RootLocus, StartRoot
    from app.numerics.statespace import AeroelasticSystem
    from app.schemas.models import LawSpec, SensorSpec

Progress = Callable[[str, float], None]

MAX_SYNC_FLUTTER_POINTS = 400


def _need_aero(entry: CachedModel) -> None:
    if entry.aero is None:
        raise Conflict("this model has no aerodynamics; define it with an 'aero' section", field="model_id")


def rfa_warnings(entry: CachedModel) -> list[str]:
    """Warnings every stability answer of the model carries (an automatic RFA that missed its tolerance).

    JSON answers list them in ``warnings`` (flutter, root loci, state space, sweeps, frequency and time
    responses); plots, CSV and npz downloads carry none, as the model's summary already says so.
    """
    w = getattr(entry.aero, "warning", "") if entry.aero is not None else ""
    return [w] if w else []


def _flight_kwargs(f: Flight, n_points: int | None = None) -> dict[str, Any]:
    """Search arguments of a flight; ``n_points`` is the initial grid when the flight sets none."""
    kw: dict[str, Any] = {"condition": f.condition}
    if f.n_points is not None or n_points is not None:
        kw["n_points"] = f.n_points if f.n_points is not None else n_points
    if f.condition == "nonmatched":
        kw.update(q_range=tuple(f.q_range), V=f.velocity)
    else:
        kw.update(rho=f.density)
        if f.q_range is not None:
            kw["q_range"] = tuple(f.q_range)
        else:
            kw["V_range"] = tuple(f.V_range)
    return kw


def _matrices(entry: CachedModel, vals: np.ndarray, damping: str, keep: dict | None = None,
              field: str = "variation") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from app.numerics.aeroelastic import structural_matrices

    sol = solve_checked(entry, vals, field)
    if keep is not None:
        keep["solution"] = sol  # reused by the crossing estimates
    return structural_matrices(sol, np.asarray(entry.reduced.GB_b), damping)


METHOD_NAMES = {"state-space": "state_space", "closed-loop state-space": "state_space", "p-k": "pk"}
"""The numerics' method names → the API's (the values of the request's ``method``)."""


def crossing_out(c: Crossing, branch_hz: bool = True) -> dict[str, Any]:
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
        "method": METHOD_NAMES.get(c.method, c.method),
        "q_rtol": float(c.q_rtol),
    }


def flight_q_lo(f: Flight) -> float:
    """The low end of a flight's dynamic-pressure range (``q_range``, or ``rho V_lo^2 / 2`` from ``V_range``)."""
    if f.q_range is not None:
        return float(f.q_range[0])
    return 0.5 * float(f.density) * float(f.V_range[0]) ** 2


def start_out(r: StartRoot) -> dict[str, Any]:
    """One root unstable at the range's low end, as the flutter answer lists it (``unstable_at_start``)."""
    lam = complex(r.eigenvalue)
    return {
        "type": r.kind,
        "dynamic_pressure": float(r.q),
        "velocity": float(r.V),
        "eigenvalue": [lam.real, lam.imag],
        "frequency_hz": abs(lam.imag) / (2 * np.pi),
        "damping_ratio": -lam.real / abs(lam) if abs(lam) > 0 else None,
        "branch": {
            "kind": r.branch_kind,
            "mode": None if r.mode is None else int(r.mode),
            "frequency_hz_at_q0": float(r.branch_omega0) / (2 * np.pi) if np.isfinite(r.branch_omega0) else None,
        },
    }


def _sign_negative_stiffness(sol, *groups: list[dict[str, Any]]) -> None:  # noqa: ANN001
    """A structural branch whose mode has negative stiffness starts at -sqrt|lambda| / 2 pi, as the frequency answer
    writes that mode (Eqs. 19, 23), instead of the 0 the branch identification clips it to."""
    if sol is None or not np.any(sol.unstable):
        return
    omega = np.asarray(sol.omega_a, dtype=float)[0]
    for recs in groups:
        for r in recs:
            br = r["branch"]
            m = br.get("mode")
            if br.get("kind") == "structural" and m is not None and 0 < m <= omega.size and omega[m - 1] < 0:
                br["frequency_hz_at_q0"] = float(omega[m - 1]) / (2 * np.pi)


def start_warning(starts: list[dict[str, Any]], q_unit: str | None) -> str | None:
    """The warning of an answer whose case is already unstable at the range's low end (None if it is not)."""
    if not starts:
        return None

    def name(r: dict[str, Any]) -> str:
        br = r["branch"]
        article = "an" if br["kind"][:1] in ("a", "e", "i", "o", "u") else "a"
        who = f"mode {br['mode']}" if br["mode"] is not None else f"{article} {br['kind']} root"
        what = "a real root" if r["type"] == "divergence" else f"{r['frequency_hz']:.4g} Hz"
        return f"{who} ({what}, Re s = {r['eigenvalue'][0]:+.4g} 1/s)"

    unit = f" {q_unit}" if q_unit else ""
    return (f"the case is unstable at the low end of the flight range (q = {starts[0]['dynamic_pressure']:.6g}{unit}): "
            f"{', '.join(name(r) for r in starts)} already in the right half-plane there (unstable_at_start); "
            "'flutter' and 'divergence' are only the first crossings inside the range")


def _system(entry: CachedModel, vals: np.ndarray, damping: str, keep: dict | None = None) -> AeroelasticSystem:
    """Eq. 14 of one actual case: GM_ba, GB_ba (or GB_b), GK_ba with the basic system's RFA."""
    from app.numerics.statespace import AeroelasticSystem

    aero = entry.aero
    GM, GB, GK = _matrices(entry, vals, damping, keep)
    if keep is not None:
        keep["GM_GK"] = GM[0], GK[0]  # reused to name a divergence's branch
    return AeroelasticSystem.from_rfa(GM[0], GB[0], GK[0], aero.rfa, aero.b, k_range=aero.k_range)


def _need_control(entry: CachedModel) -> None:
    if entry.control is None:
        raise Conflict("this model has no control system; define it with a 'control' section", field="loop")


def _law(entry: CachedModel, spec: LawSpec | None, values: np.ndarray | None = None) -> ControlLaw:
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


def _sweep_laws(entry: CachedModel, spec: LawSpec | None, vals: np.ndarray) -> ControlLaw | list[ControlLaw]:
    """One law for the whole sweep, or one per point when the law is scheduled on variation values."""
    from app.schemas.models import LawSpec

    _need_control(entry)
    sched = spec if spec is not None else LawSpec.model_validate(entry.definition_control["law"])
    if sched.schedule is None:
        return _law(entry, spec)
    return [_law(entry, spec, v) for v in vals]


def _solve_flutter(entry: CachedModel, body: FlutterQuery, vals: np.ndarray,
                   keep: dict | None = None, n_points: int | None = None, exact_branches: bool = False,
                   seed_grid: np.ndarray | None = None, max_points: int | None = None) -> FlutterResult:
    """Crossings (and the tracked locus) of one case; ``n_points`` as in :func:`_flight_kwargs`;
    ``exact_branches`` for a locus that is shown, ``seed_grid`` points added to the initial grid
    (see :func:`app.numerics.stability.find_crossings`), ``max_points`` the state-space refinement
    cap (:func:`app.services.query_costs.search_limits`; default the numerics')."""
    from app.numerics.control import closed_loop_flutter
    from app.numerics.stability import flutter_search, pk_flutter

    aero = entry.aero
    kw = _flight_kwargs(body.flight, n_points)
    if body.loop == "closed" and body.method == "pk":
        raise InvalidInput("closed-loop flutter comes from the state-space model; use method 'state_space'", field="method")
    try:
        if body.method == "pk":
            GM, GB, GK = _matrices(entry, vals, body.damping, keep)
            return pk_flutter(GM[0], GB[0], GK[0], aero.k, aero.Q_b, aero.b, q_rtol=body.q_rtol, **kw)
        if max_points is not None:
            kw["max_points"] = max_points
        system = _system(entry, vals, body.damping, keep)
        if body.loop == "closed":
            law = _law(entry, body.law, vals[0])
            return closed_loop_flutter(system, entry.control.actuators, entry.C_s, law, q_rtol=body.q_rtol,
                                       M_cb=entry.control_mass(vals[0]), exact_branches=exact_branches,
                                       keep=keep, seed_grid=seed_grid, **kw)
        return flutter_search(system, q_rtol=body.q_rtol, exact_branches=exact_branches, seed_grid=seed_grid, **kw)
    except (ValueError, ArithmeticError) as exc:
        raise invalid_numerics(exc, "flight") from None


#: Fields of a flutter query that shape its search, besides the variation: the key of its seed grid.
_SEARCH_FIELDS = {"flight", "method", "damping", "q_rtol", "loop", "law"}


def basic_grid(entry: CachedModel, body: FlutterQuery, max_points: int | None = None) -> np.ndarray | None:
    """The basic case's refined search grid for this query's flight, loop and law (state space), or None.

    Computed once per model build and search (the basic case's own flutter
    search) and kept with the cached model: each variation's search starts
    from it (``seed_grid``), so the steps the basic case had to split, where
    roots veer or crowd, start split instead of costing refinement rounds
    again.  (The basic locus with every step resolved would split among
    deep-stable lag roots too, which the crossing searches settle without
    splitting: on Roger fits that grid is three times the size, and costs
    more eigenvalue solves than the rounds it saves.)  The variation's search
    keeps its own grid's points and still splits where its steps are unclear,
    so the crossings are those of an unseeded search to ``q_rtol``.  None for
    p-k, or where the basic case has no answer of its own.
    """
    if body.method != "state_space":
        return None
    key = json.dumps(body.model_dump(mode="json", include=_SEARCH_FIELDS), sort_keys=True)
    hit = entry.grids.get(key)
    if hit is None:
        basic = values_matrix(entry, variation={})
        try:
            res = _solve_flutter(entry, body, basic, max_points=max_points)
            hit = np.asarray(res.root_locus.q, dtype=float)
        except InvalidInput:
            hit = np.zeros(0)
        entry.grids.put(key, hit, hit.nbytes)
    return hit if hit.size else None


def flutter(ctx: Context, tenant_id: str, model_id: str, body: FlutterQuery) -> dict[str, Any]:
    entry = load_reduced(ctx, tenant_id, model_id)
    _need_aero(entry)
    vals = values_matrix(entry, variation=body.variation)
    cap = query_costs.search_limits(ctx, entry, body)
    keep: dict[str, Any] = {}
    res = _solve_flutter(entry, body, vals, keep, seed_grid=basic_grid(entry, body, cap), max_points=cap)
    crossings = [crossing_out(c) for c in res.crossings]
    from app.services.stability_plots import name_divergence

    if body.estimates:
        from app.services.flutter_trust import annotate

        annotate(entry, body, vals, res, crossings, body.error_threshold or ctx.settings.flutter_error_threshold,
                 solution=keep.get("solution"), keep=keep)
    # A closed loop's divergence is named from its eigenvector, which the estimates have formed.
    name_divergence(entry, vals, body.damping, crossings, keep.get("GM_GK"), body, vectors=keep.get("vectors"))
    first_f = next((c for c in crossings if c["type"] == "flutter" and c["direction"] == "destabilizing"), None)
    first_d = next((c for c in crossings if c["type"] == "divergence" and c["direction"] == "destabilizing"), None)
    out = {
        "model_id": model_id,
        "build_version": entry.build_version,
        "variation": dict(zip(entry.names, vals[0].tolist())),
        "method": body.method,
        "loop": body.loop,
        "damping": body.damping,
        "modal_damping": np.asarray(entry.reduced.zeta, dtype=float).tolist(),
        "flight": body.flight.model_dump(),
        "flutter": first_f,
        "divergence": first_d,
        "crossings": crossings,
        "spurious": [crossing_out(c) for c in res.spurious],
        "unstable_at_start": [start_out(r) for r in res.unstable_at_start],
        "unresolved_steps": int(getattr(res.root_locus, "unresolved_steps", 0)),
        "k_range": list(entry.aero.k_range),
        "units": _model_units(ctx, tenant_id, model_id, entry),
        "warnings": rfa_warnings(entry),
    }
    _sign_negative_stiffness(keep.get("solution"), out["crossings"], out["spurious"], out["unstable_at_start"])
    unstable = start_warning(out["unstable_at_start"], out["units"].get("dynamic_pressure"))
    if unstable:
        out["warnings"] = [unstable, *(out["warnings"] or [])]
    if out["unresolved_steps"]:
        out["warnings"] = [*(out["warnings"] or []), unresolved_warning(out["unresolved_steps"], cap, entry, body)]
    if body.estimates:
        from app.services.flutter_trust import estimate_warnings

        out.setdefault("warnings", []).extend(estimate_warnings(first_f, first_d,
                                                                full_order=entry.reduced.backend != "modal-basis"))
    return out


def unresolved_warning(n: int, cap: int | None, entry: CachedModel, body: FlutterQuery, *, locus: bool = False) -> str:
    """Why an answer whose tracking left ``n`` steps ambiguous at its refinement cap ``cap`` may name a
    crossing after the wrong branch (``locus``, a root-locus answer: may swap two branches), and what
    raises the cap."""
    lowered = cap is not None and cap < query_costs.default_cap(body, _N_POINTS_LOCUS if locus else None)
    why = (f", lowered to {cap} grid points to fit FICTUS_MAX_QUERY_FLOPS for {query_costs.states(entry, body.loop, body.law)}"
           " states" if lowered else "")
    then = ("there two roots that meet are joined to their branches by the closest prediction, so which "
            "continues which branch can be swapped; the roots themselves are exact" if locus else
            "the crossings are located on the roots, but a crossing there may be named after the wrong branch")
    return (f"the root tracking left {n} step(s) ambiguous at its refinement cap{why} (unresolved_steps): {then}"
            + ("; fewer flight.n_points or a smaller model leave more room" if lowered else ""))


def returned_locus(entry: CachedModel, body: RootLocusQuery, vals: np.ndarray,
                   max_points: int | None = None) -> RootLocus:
    """The tracked locus a root-locus answer or plot shows: the finer ``_N_POINTS_LOCUS`` grid
    unless the flight sets ``n_points`` (the crossing searches start coarser; both locate
    crossings to ``q_rtol``); ``max_points`` as in :func:`_solve_flutter`.

    The branches are tracked from ``q = 0`` (matched flight: a tiny q), where they are named, but
    only the flight's own range is shown: the points from its low end (a point of every grid) on.
    """
    from app.numerics.stability import root_locus as rl

    if body.loop == "closed":
        locus = _solve_flutter(entry, body, vals, n_points=_N_POINTS_LOCUS, exact_branches=True,
                               max_points=max_points).root_locus
    else:
        kw = _flight_kwargs(body.flight, _N_POINTS_LOCUS)
        if max_points is not None:
            kw["max_points"] = max_points
        # Lag branches not shown: which of Roger's repeated lag roots continues which is left unresolved.
        locus = rl(_system(entry, vals, body.damping), resolve_lags=body.include_lags, **kw)
    return in_flight_range(locus, flight_q_lo(body.flight))


def in_flight_range(locus: RootLocus, q_lo: float) -> RootLocus:
    """``locus`` from its point at ``q_lo`` on (the tracking below it only names the branches)."""
    i = int(np.searchsorted(locus.q, q_lo * (1.0 - 1e-12), side="left"))
    if i <= 0:
        return locus
    V = np.asarray(locus.V)
    return dataclasses.replace(locus, q=locus.q[i:], V=V[i:] if V.ndim else V, roots=locus.roots[i:])


def root_locus(ctx: Context, tenant_id: str, model_id: str, body: RootLocusQuery) -> dict[str, Any] | bytes:
    entry = load_reduced(ctx, tenant_id, model_id)
    _need_aero(entry)
    if body.method != "state_space":
        raise InvalidInput("root loci come from the state-space model; use method 'state_space'", field="method")
    vals = values_matrix(entry, variation=body.variation)
    if body.format != "json":
        from app.services.stability_plots import draw_locus

        return draw_locus(ctx, tenant_id, model_id, entry, body, vals, (body.plot,))[body.plot]
    cap = query_costs.search_limits(ctx, entry, body, _N_POINTS_LOCUS)
    try:
        locus = returned_locus(entry, body, vals, cap)
    except (ValueError, ArithmeticError) as exc:
        raise invalid_numerics(exc, "flight") from None
    # A divergence's real root is often no mode's upper member (the other member of a split pair, or a
    # lag root): it is listed too, so the branch that diverges is in the answer.
    diverging = locus.diverging()
    idx = [i for i, br in enumerate(locus.branches)
           if (br.kind == "structural" and getattr(br, "upper", True))
           or (body.include_lags and br.kind != "structural") or diverging[i]]
    branches = []
    for i in idx:
        br = locus.branches[i]
        branches.append({
            "kind": br.kind,
            "mode": br.mode,
            "member": None if br.kind != "structural" else ("upper" if getattr(br, "upper", True) else "lower"),
            "diverges": bool(diverging[i]),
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
        "warnings": rfa_warnings(entry) + ([unresolved_warning(int(locus.unresolved_steps), cap, entry, body, locus=True)]
                                           if locus.unresolved_steps else []),
    }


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
    _check_finite_system(out, body.dynamic_pressure, body.velocity, entry.aero.b)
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


def sweep_size(body: SweepQuery) -> int:
    """Points of the sweep's grid: the product of the parameter lists' lengths (exact, no overflow)."""
    return math.prod(len(v) for v in body.parameters.values())


def sweep_limit(ctx: Context, body: SweepQuery, *, synchronous: bool) -> tuple[int, str]:
    """Most grid points this sweep may have, and the name of the limit."""
    s = ctx.settings
    if synchronous:
        if body.flutter is not None:
            return MAX_SYNC_FLUTTER_POINTS, "synchronous flutter sweep points"
        return s.max_batch, "FICTUS_MAX_BATCH"
    if body.flutter is not None:
        return s.max_sweep_flutter_points, "FICTUS_MAX_SWEEP_FLUTTER_POINTS"
    return s.max_sweep_points, "FICTUS_MAX_SWEEP_POINTS"


def check_sweep(ctx: Context, entry: CachedModel, body: SweepQuery, model_id: str, *, synchronous: bool) -> None:
    """Everything about a sweep that can be refused before its grid exists.

    The size is the product of the list lengths, checked before any array is
    allocated. Values must be finite and bounded. The actual mass matrix is
    affine in the variation values, and the set of values where it is
    positive definite is convex, so checking the grid's corners (at most four
    cases) proves every point of the box valid, or names a point that is not.
    """
    names = list(body.parameters)
    index = {n: i for i, n in enumerate(entry.names)}
    unknown = [n for n in names if n not in index]
    if unknown:
        raise InvalidInput(f"unknown variation name(s) {unknown}; this model has {entry.names}", field="parameters")
    unknown = [n for n in body.fixed if n not in index]
    if unknown:
        raise InvalidInput(f"unknown variation name(s) {unknown}; this model has {entry.names}", field="fixed")
    both = sorted(set(names) & set(body.fixed))
    if both:
        raise InvalidInput(f"{both} both swept and fixed; give each parameter once", field="fixed")
    n_pts = sweep_size(body)
    limit, limit_name = sweep_limit(ctx, body, synchronous=synchronous)
    if n_pts > limit:
        extra: dict[str, Any] = {"limit": limit, "limit_name": limit_name, "points": n_pts}
        hint = ""
        if synchronous:
            extra["job_endpoint"] = f"/v1/models/{model_id}/sweep-jobs"
            hint = f"; submit it as a job with POST /v1/models/{model_id}/sweep-jobs"
        raise PayloadTooLarge(f"{n_pts} sweep points exceed the {'synchronous ' if synchronous else ''}limit of "
                              f"{limit} ({limit_name}){hint}", field="parameters", extra=extra)
    flops = query_costs.sweep_flops(entry, body.flutter, body.frequencies, n_pts)
    check = query_costs.check_query if synchronous else query_costs.check_job
    check(ctx, flops, f"a sweep of {n_pts} points", "parameters",
          "sweep fewer points" + (f" or submit a job to /v1/models/{model_id}/sweep-jobs" if synchronous else ""))
    fixed = np.array([list(body.fixed.values())], dtype=float)
    check_values(fixed, list(body.fixed), "fixed")
    for n in names:
        check_values(np.asarray(body.parameters[n], dtype=float)[:, None], [n], f"parameters.{n}")
    base = entry.basic.copy()
    for n, v in body.fixed.items():
        base[index[n]] = v
    corners = [base]
    for n in names:
        g = body.parameters[n]
        lo, hi = min(g), max(g)
        nxt = []
        for c in corners:
            for v in ((lo, hi) if hi != lo else (lo,)):
                c2 = c.copy()
                c2[index[n]] = v
                nxt.append(c2)
        corners = nxt
    for c in corners:
        try:
            entry.solve(c[None, :])
        except ValueError as exc:
            at = ", ".join(f"{n} = {float(c[index[n]])!r}" for n in names + list(body.fixed))
            reason = re.sub(r" for case\(s\) \[[^\]]*\]", "", str(exc).removeprefix("values: "))
            raise InvalidInput(f"at the grid point {at}: {reason}", field="fixed" if body.fixed else "parameters") from None


def sweep_grid(entry: CachedModel, body: SweepQuery) -> tuple[list[str], np.ndarray, tuple[int, ...]]:
    """The grid's (N, P) values, in the order of the parameters (row-major, the first slowest)."""
    names = list(body.parameters)
    index = {n: i for i, n in enumerate(entry.names)}
    grids = [np.asarray(body.parameters[n], dtype=float) for n in names]
    mesh = np.meshgrid(*grids, indexing="ij")
    shape = mesh[0].shape
    vals = np.tile(entry.basic, (mesh[0].size, 1))
    for n, v in body.fixed.items():
        vals[:, index[n]] = v
    for n, m in zip(names, mesh):
        vals[:, index[n]] = m.ravel()
    return names, vals, shape


def sweep(ctx: Context, tenant_id: str, model_id: str, body: SweepQuery, *, synchronous: bool = True,
          progress: Progress | None = None) -> dict[str, Any]:
    """Frequencies and flutter over a one- or two-parameter grid, vectorized over points."""
    entry = load_reduced(ctx, tenant_id, model_id)
    if body.flutter is not None:
        _need_aero(entry)
    check_sweep(ctx, entry, body, model_id, synchronous=synchronous)
    names, vals, shape = sweep_grid(entry, body)
    out: dict[str, Any] = {"model_id": model_id, "parameters": names, "shape": list(shape), "values": vals.tolist(),
                           "all_parameters": entry.names, "units": _model_units(ctx, tenant_id, model_id, entry)}
    points = sweep_points(ctx, entry, vals, frequencies=body.frequencies, n_modes=body.n_modes, flutter=body.flutter,
                          progress=progress)
    out.update(sweep_points_json(points))
    if body.flutter is not None:
        out["warnings"] = with_start_warning(rfa_warnings(entry), points, body.flutter.flight,
                                             out["units"].get("dynamic_pressure"))
    return out


def sweep_points(ctx: Context, entry: CachedModel, vals: np.ndarray, *, frequencies: bool = True,
                 n_modes: int | None = None, flutter: FlutterQuery | None = None,
                 progress=None) -> dict[str, np.ndarray]:  # noqa: ANN001
    """The per-point answers of a sweep on the rows ``vals`` of its grid, as arrays.

    Each row's answer depends on that row alone, so a sweep split into parts
    (:mod:`app.services.sweep_jobs`) and concatenated equals the sweep in one piece.
    Keys: ``frequency_hz``, ``flagged`` (rows x modes) when frequencies are asked;
    ``q_F``, ``f_F_hz``, ``mode``, ``q_D`` and ``unstable_at_start`` when flutter is.
    """
    out: dict[str, np.ndarray] = {}
    if frequencies:
        sol = solve_frequencies(entry, vals, "parameters")
        m = sol["omega_a"].shape[1] if n_modes is None else min(n_modes, sol["omega_a"].shape[1])
        out["frequency_hz"] = sol["omega_a"][:, :m] / (2 * np.pi)
        out["flagged"] = sol["flagged"][:, :m]
    if flutter is not None:
        _need_aero(entry)
        out.update(_sweep_flutter(entry, flutter, vals, progress, workers=ctx.settings.sweep_threads or None))
    return out


def sweep_points_json(points: dict[str, np.ndarray]) -> dict[str, Any]:
    """The JSON fields of a sweep result from :func:`sweep_points` arrays (non-finite values as null)."""
    nan = lambda a: [None if not np.isfinite(x) else float(x) for x in a]  # noqa: E731
    out: dict[str, Any] = {}
    if "frequency_hz" in points:
        out["frequency_hz"] = points["frequency_hz"].tolist()
        out["flagged"] = points["flagged"].tolist()
    if "q_F" in points:
        out["flutter_dynamic_pressure"] = nan(points["q_F"])
        out["flutter_frequency_hz"] = nan(points["f_F_hz"])
        out["flutter_mode"] = [int(x) if x >= 0 else None for x in points["mode"]]
        out["divergence_dynamic_pressure"] = nan(points["q_D"])
        if "unstable_at_start" in points:
            out["unstable_at_start"] = [bool(x) for x in points["unstable_at_start"]]
    return out


def with_start_warning(warnings: list[str] | None, points: dict[str, np.ndarray], flight: Flight,
                       q_unit: str | None, what: str = "points", then: str = "") -> list[str]:
    """``warnings`` led by the warning of a sweep (or Monte-Carlo job) whose ``what`` are already unstable at
    the flight range's low end, when any are; ``then`` ends that warning."""
    start = points.get("unstable_at_start")
    n = 0 if start is None else int(np.count_nonzero(start))
    if n == 0:
        return list(warnings or [])
    unit = f" {q_unit}" if q_unit else ""
    return [f"{n} of {start.size} {what} are unstable at the low end of the flight range "
            f"(q = {flight_q_lo(flight):.6g}{unit}; unstable_at_start): their flutter and divergence "
            f"dynamic pressures are only the first crossings inside the range{then}", *(warnings or [])]


def _sweep_flutter(entry: CachedModel, fq: FlutterQuery, vals: np.ndarray, progress: Progress | None = None,
                   workers: int | None = None) -> dict[str, Any]:
    from app.numerics import stability as fl

    aero = entry.aero
    GM, GB, GK = _matrices(entry, vals, fq.damping, field="parameters")
    kw = _flight_kwargs(fq.flight)
    n = vals.shape[0]
    q_F = np.full(n, np.nan)
    w_F = np.full(n, np.nan)
    q_D = np.full(n, np.nan)
    mode = np.full(n, -1)
    start = np.zeros(n, bool)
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
        except (ValueError, ArithmeticError) as exc:
            raise invalid_numerics(exc, "flutter.flight") from None
        q_F, w_F, q_D = np.asarray(res.q_F), np.asarray(res.omega_F), np.asarray(res.q_D)
        mode, start = np.asarray(res.mode), np.asarray(res.unstable_at_start, dtype=bool)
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
            start[i] = bool(r1.unstable_at_start)
            if progress is not None and i % 10 == 0:
                progress("sweep", 5.0 + 90.0 * i / n)
    return {"q_F": np.asarray(q_F, dtype=float), "f_F_hz": np.asarray(w_F, dtype=float) / (2 * np.pi),
            "mode": np.asarray(mode, dtype=np.int64), "q_D": np.asarray(q_D, dtype=float),
            "unstable_at_start": np.asarray(start, dtype=bool)}


def sweep_csv(result: dict[str, Any]) -> bytes:
    """One row per grid point: parameter values, frequencies, flutter and divergence.

    The dynamic pressures' header carries the unit recorded on upload (``flutter_dynamic_pressure [Pa]``) when one is
    known (``result["units"]``); parameter columns keep the bare variation names.
    """
    names = result["all_parameters"]
    cols = list(names)
    freqs = result.get("frequency_hz")
    if freqs:
        cols += [f"f{i + 1}_hz" for i in range(len(freqs[0]))]
    has_fl = "flutter_dynamic_pressure" in result
    if has_fl:
        q_unit = (result.get("units") or {}).get("dynamic_pressure")
        q_tag = f" [{q_unit}]" if q_unit else ""
        cols += [f"flutter_dynamic_pressure{q_tag}", "flutter_frequency_hz", "flutter_mode",
                 f"divergence_dynamic_pressure{q_tag}"]
    has_start = has_fl and "unstable_at_start" in result
    if has_start:
        cols.append("unstable_at_start")
    lines = [",".join(cols)]
    fmt = lambda x: "" if x is None else repr(float(x)) if not isinstance(x, int) else str(x)  # noqa: E731
    for i, row in enumerate(result["values"]):
        cells = [fmt(v) for v in row]
        if freqs:
            cells += [fmt(v) for v in freqs[i]]
        if has_fl:
            cells += [fmt(result["flutter_dynamic_pressure"][i]), fmt(result["flutter_frequency_hz"][i]),
                      fmt(result["flutter_mode"][i]), fmt(result["divergence_dynamic_pressure"][i])]
        if has_start:
            cells.append("true" if result["unstable_at_start"][i] else "false")
        lines.append(",".join(cells))
    return ("\n".join(lines) + "\n").encode()


def sweep_plot(result: dict[str, Any], fmt: str) -> bytes:
    """The plot of a sweep result (see :func:`app.services.stability_plots.sweep_plot`)."""
    from app.services import stability_plots

    return stability_plots.sweep_plot(result, fmt)


def _model_units(ctx: Context, tenant_id: str, model_id: str, entry: CachedModel) -> dict[str, Any]:
    from app.services.units import model_units

    return model_units(ctx, tenant_id, model_id, entry)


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
    except (ValueError, ArithmeticError) as exc:
        raise invalid_numerics(exc, "law") from None
    out = {"A": A, "B": B, "C": C, "D": D}
    _check_finite_system(out, body.dynamic_pressure, body.velocity, entry.aero.b)
    if body.format == "npz":
        buf = io.BytesIO()
        np.savez(buf, **out)
        return buf.getvalue()
    return {"variation": dict(zip(entry.names, vals[0].tolist())), "loop": body.loop,
            "dynamic_pressure": body.dynamic_pressure, "velocity": body.velocity,
            "inputs": "[delta_c or r (n_c); w_g, w_g', w_g'' per gust column]", "outputs": "sensors",
            **{k: np.ascontiguousarray(v) for k, v in out.items()}}


def _check_finite_system(arrays: dict[str, np.ndarray], q: float, V: float, b: float) -> None:
    """Refuse a flight condition whose Eq. 14 matrices are not finite (e.g. V so small that V/b underflows
    and q b²/V² overflows), rather than answer with nulls."""
    bad = [k for k, a in arrays.items() if not np.isfinite(a).all()]
    if bad:
        raise InvalidInput(
            f"dynamic_pressure = {q:g} and velocity = {V:g} with the table's semichord b = {b:g} give non-finite "
            f"entries in {', '.join(bad)} (q b/V = {q * b / V:g}, V/b = {V / b:g}); use a physical flight condition "
            "in the table's units", field="velocity")


def _control_case(ctx: Context, tenant_id: str, model_id: str,
                  body: FrequencyResponseQuery | TimeResponseQuery) -> tuple[CachedModel, np.ndarray, Any, list, Any]:
    """(model, variation row, Eq. 14 system, actuators, control-surface mass coupling) of a response query."""
    entry = load_reduced(ctx, tenant_id, model_id)
    _need_aero(entry)
    _need_control(entry)
    vals = values_matrix(entry, variation=body.variation)
    return entry, vals, _system(entry, vals, body.damping), entry.control.actuators, entry.control_mass(vals[0])


def frequency_response(ctx: Context, tenant_id: str, model_id: str, body: FrequencyResponseQuery) -> dict[str, Any] | bytes:
    """Open-loop responses from actuator commands (and gusts) to sensors; loop margins for single loops."""
    from app.numerics import control as ctl

    entry, vals, system, acts, M_c = _control_case(ctx, tenant_id, model_id, body)
    N = query_costs.states(entry, "open_control")
    # A complex LU and solve per frequency, for the response and the loop transfer.
    query_costs.check_query(ctx, body.n_points * 2 * 4 * query_costs.LU_FLOPS * float(N) ** 3,
                            f"a frequency response of {N} states at {body.n_points} frequencies", "n_points",
                            "ask for fewer n_points")
    omega = np.geomspace(body.omega_range[0], body.omega_range[1], body.n_points)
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
    except (ValueError, ArithmeticError) as exc:
        raise invalid_numerics(exc, "law") from None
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
            "real": np.ascontiguousarray(H.real), "imag": np.ascontiguousarray(H.imag), "margins": margins,
            "warnings": rfa_warnings(entry)}


def time_response(ctx: Context, tenant_id: str, model_id: str, body: TimeResponseQuery) -> dict[str, Any] | bytes:
    """Sensor outputs and surface deflections after a command step or a 1 − cos gust (scipy.signal.lsim)."""
    from app.numerics import control as ctl
    from app.numerics.control.blocks import _stack_actuators

    entry, vals, system, acts, M_c = _control_case(ctx, tenant_id, model_id, body)
    query_costs.check_time_response(ctx, query_costs.states(entry, "closed" if body.loop == "closed" else "open_control",
                                                            body.law), body.n_steps)
    n_c = len(acts)
    try:
        if body.loop == "open":
            A, B, C, D = ctl.open_loop_system(system, body.dynamic_pressure, body.velocity, acts, entry.C_s, M_cb=M_c)
        else:
            A, B, C, D = ctl.closed_loop_system(system, body.dynamic_pressure, body.velocity, acts, entry.C_s,
                                                _law(entry, body.law, vals[0]), M_cb=M_c)
    except (ValueError, ArithmeticError) as exc:
        raise invalid_numerics(exc, "law") from None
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
        from app.services.stability_plots import time_plot

        return time_plot(ctx, tenant_id, model_id, entry, t, y, delta, names_y, _sensor_specs(entry), body.format)
    return {"variation": dict(zip(entry.names, vals[0].tolist())), "loop": body.loop, "t": t,
            "outputs": names_y, "y": np.ascontiguousarray(y), "deflections": np.ascontiguousarray(delta),
            "warnings": rfa_warnings(entry)}


def _sensor_specs(entry: CachedModel) -> list[SensorSpec]:
    from app.schemas.models import ControlSpec

    return ControlSpec.model_validate(entry.definition_control).sensors


def _f(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)
