"""``fictus flutter|root-locus|state-space|sweep``: the Eq. 14 stability queries and parameter sweeps."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from app.cli.args import (EXIT_OK, Commands, UsageError, assignments, flight_conditions, json_arg, output_format,
                          parse_grid)
from app.cli.output import (DEFAULT_TABLE_MODES, Progress, Units, case_text, emit, key_values, num, table, units_for,
                            write_output)


def _crossing_row(c: Any) -> list[Any]:
    return [c.type, c.direction, c.dynamic_pressure, c.velocity, c.frequency_hz, c.reduced_frequency,
            c.branch_mode, ",".join(map(str, c.main_participants)) or "-", "yes" if c.valid else "no"]


def render_flutter(r: Any, units: Units = Units()) -> str:
    lines = [f"case: {case_text(r.variation)}   method: {r.method}   damping: {r.raw.get('damping', '-')}"]
    for s in r.unstable_at_start:
        br = s["branch"]
        who = f"mode {br['mode']}" if br.get("mode") else f"{br.get('kind', 'lag')} root"
        what = "real root" if s["type"] == "divergence" else f"f = {num(s['frequency_hz'])} Hz"
        lines.append(f"UNSTABLE at the start of the range (q = {units.value(s['dynamic_pressure'], 'q')}): {who}, "
                     f"{what}, Re s = {num(s['eigenvalue'][0])} 1/s; the crossings below are not the onset")
    for label, c in (("flutter", r.flutter), ("divergence", r.divergence)):
        if c is None:
            lines.append(f"{label}: none in the flight range")
        else:
            lines.append(f"{label}: q = {units.value(c.dynamic_pressure, 'q')}, V = {units.value(c.velocity, 'V')}, "
                         f"f = {num(c.frequency_hz)} Hz, "
                         f"k = {num(c.reduced_frequency, 4)}, branch of mode {c.branch_mode if c.branch_mode else 'lag'}")
    heads = ["type", "direction", units.label("q", "q"), units.label("V", "V"), "f (Hz)", "k", "mode", "participants",
             "valid"]
    if r.crossings:
        lines += ["", "crossings", table(heads, [_crossing_row(c) for c in r.crossings])]
    if r.spurious:
        lines += ["", "outside the tabulated k range", table(heads, [_crossing_row(c) for c in r.spurious])]
    if r.warnings:
        lines += [""] + [f"warning: {w}" for w in r.warnings]
    return "\n".join(lines)


def render_root_locus(rl: Any, units: Units = Units()) -> str:
    q = rl.dynamic_pressure
    rows = []
    for j, b in enumerate(rl.branches):
        re = rl.roots[:, j].real
        i_max = int(re.argmax()) if re.size else 0
        rows.append([b["mode"] if b["mode"] is not None else "lag", b["kind"], rl.frequency_hz[0, j] if q.size else None,
                     rl.frequency_hz[-1, j] if q.size else None, re.max() if re.size else None, q[i_max] if q.size else None])
    span = f"{num(q.min() if q.size else None)}..{units.value(q.max() if q.size else None, 'q')}"
    head = f"case: {case_text(rl.variation)}   {q.size} points, q {span}"
    return head + "\n" + table(["mode", "kind", "f at q_min (Hz)", "f at q_max (Hz)", "max Re(s) (1/s)",
                                 units.label("at q", "q")], rows)


def render_state_space(ss: Any, units: Units = Units()) -> str:
    import numpy as np

    ev = np.linalg.eigvals(ss.A)
    pairs = [("A", f"{ss.A.shape[0]} x {ss.A.shape[1]}"), ("B", "-" if ss.B is None else f"{ss.B.shape[0]} x {ss.B.shape[1]}"),
             ("q, V", f"{units.value(ss.dynamic_pressure, 'q')}, {units.value(ss.velocity, 'V')}"),
             ("states", f"{ss.states[0]} .. {ss.states[-1]}" if ss.states else "-"),
             ("max Re(eig A)", f"{num(float(ev.real.max()))} 1/s" if ev.size else None)]
    return key_values(pairs)


def render_sweep(s: Any, n_modes: int | None = None, units: Units = Units()) -> str:
    idx = [s.all_parameters.index(p) for p in s.parameters]
    heads = list(s.parameters)
    m = 0
    if s.frequency_hz is not None and s.frequency_hz.size:
        m = s.frequency_hz.shape[1] if n_modes else min(DEFAULT_TABLE_MODES, s.frequency_hz.shape[1])
        heads += [f"f{i + 1} (Hz)" for i in range(m)]
    fl = s.flutter_dynamic_pressure is not None
    if fl:
        heads += [units.label("q_F", "q"), "f_F (Hz)", "mode", units.label("q_D", "q")]
    rows = []
    for i in range(s.values.shape[0]):
        row: list[Any] = [s.values[i, j] for j in idx]
        if m:
            row += s.frequency_hz[i, :m].tolist()
        if fl:
            mode = int(s.flutter_mode[i])
            row += [s.flutter_dynamic_pressure[i], s.flutter_frequency_hz[i], mode if mode >= 0 else None,
                    s.divergence_dynamic_pressure[i]]
        rows.append(row)
    return table(heads, rows)


def cmd_flutter(fx: Any, args: argparse.Namespace) -> int:
    r = fx.flutter(args.id, assignments(args.set, "--set"), flight_conditions(args), method=args.method, damping=args.damping,
                   q_rtol=args.q_rtol, loop=args.loop)
    emit(args, r.raw, render_flutter(r, units_for(fx, args)))
    return EXIT_OK


def cmd_root_locus(fx: Any, args: argparse.Namespace) -> int:
    fmt = output_format(args.format, args.output, ("json", "svg", "png"), "json")
    out = fx.root_locus(args.id, assignments(args.set, "--set"), flight_conditions(args), format=fmt, plot=args.plot,
                        symbol_every=args.symbol_every, include_lags=args.include_lags, damping=args.damping,
                        loop=args.loop)
    if fmt == "json":
        if args.output:
            write_output(args, json.dumps(out.raw).encode(), "json")
        else:
            emit(args, out.raw, render_root_locus(out, units_for(fx, args)))
        return EXIT_OK
    write_output(args, out, fmt)
    return EXIT_OK


def cmd_state_space(fx: Any, args: argparse.Namespace) -> int:
    fmt = output_format(args.format, args.output, ("json", "npz"), "json")
    out = fx.state_space(args.id, assignments(args.set, "--set"), args.q, args.v, format=fmt, damping=args.damping)
    if fmt == "npz":
        write_output(args, out, "npz")
    elif args.output:
        write_output(args, json.dumps(out.raw).encode(), "json")
    else:
        emit(args, out.raw, render_state_space(out, units_for(fx, args)))
    return EXIT_OK


def _sweep_flutter(args: argparse.Namespace) -> dict[str, Any] | None:
    given = any(getattr(args, a, None) is not None for a in ("density", "velocity", "v_range", "q_range"))
    if given and not args.flutter:
        raise UsageError("--flutter: flight options (--density, --velocity, --v-range, --q-range) need --flutter")
    flight = flight_conditions(args, required=args.flutter)
    if flight is None:
        return None
    return {"flight": flight, "method": args.method, "damping": args.damping, "loop": args.loop}


def emit_sweep(fx: Any, args: argparse.Namespace, fmt: str, result: Any) -> None:
    if fmt == "json":
        if args.output:
            write_output(args, json.dumps(result.raw).encode(), "json")
        else:
            emit(args, result.raw, render_sweep(result, args.n_modes, units_for(fx, args, result.model_id)))
    else:
        write_output(args, result, fmt)


def cmd_sweep(fx: Any, args: argparse.Namespace) -> int:
    fmt = output_format(args.format, args.output, ("json", "csv", "svg", "png"), "json")
    params: dict[str, list[float]] = {}
    for spec in args.param:
        name, vals = parse_grid(spec)
        if name in params:
            raise UsageError(f"--param: {name} given twice")
        params[name] = vals
    if len(params) > 2:
        raise UsageError("--param: a sweep has one or two parameters")
    fl = _sweep_flutter(args)
    fixed = assignments(args.fixed, "--fixed")
    if not args.job:
        emit_sweep(fx, args, fmt, fx.sweep(args.id, params, fl, format=fmt, fixed=fixed,
                                             frequencies=not args.no_frequencies, n_modes=args.n_modes))
        return EXIT_OK
    job = fx.submit_sweep(args.id, params, fl, fixed=fixed, frequencies=not args.no_frequencies, n_modes=args.n_modes)
    print(f"submitted {job.id}", file=sys.stderr)
    with Progress(f"sweep {job.id}") as bar:
        fx.wait_for_job(job.id, timeout=args.timeout, poll=0.3, progress_callback=bar)
    emit_sweep(fx, args, fmt, fx.download(job.id, fmt))
    return EXIT_OK


def render_frequency_response(fr: Any) -> str:
    m = fr.margins
    pairs = [("case", case_text(fr.variation)), ("inputs", ", ".join(fr.inputs)), ("outputs", ", ".join(fr.outputs)),
             ("omega", f"{num(fr.omega_rad_s.min())}..{num(fr.omega_rad_s.max())} rad/s, {fr.omega_rad_s.size} points"),
             ("gain margin", f"{num(m.get('gain_margin_db'))} dB"), ("phase margin", f"{num(m.get('phase_margin_deg'))} deg"),
             ("phase crossover", f"{num(m.get('phase_crossover_rad_s'))} rad/s"),
             ("gain crossover", f"{num(m.get('gain_crossover_rad_s'))} rad/s")]
    return key_values(pairs)


def render_time_response(tr: Any) -> str:
    names = [*tr.outputs, *(f"delta{i + 1}" for i in range(tr.deflections.shape[1]))]
    cols = [*tr.y.T, *tr.deflections.T]
    rows = [[n, c[-1], abs(c).max(), tr.t[int(abs(c).argmax())]] for n, c in zip(names, cols)]
    head = f"case: {case_text(tr.variation)}   {tr.loop} loop, t = 0..{num(tr.t[-1])} s, {tr.t.size} samples"
    return head + "\n" + table(["signal", "final", "peak |value|", "at t (s)"], rows)


def _plot_or_table(args: argparse.Namespace, fmt: str, out: Any, render: Any) -> int:
    if fmt != "json":
        write_output(args, out, fmt)
    elif args.output:
        write_output(args, json.dumps(out.raw).encode(), "json")
    else:
        emit(args, out.raw, render(out))
    return EXIT_OK


def cmd_frequency_response(fx: Any, args: argparse.Namespace) -> int:
    fmt = output_format(args.format, args.output, ("json", "svg", "png"), "json")
    out = fx.frequency_response(args.id, assignments(args.set, "--set"), args.q, args.v,
                                omega_range=args.omega_range, n_points=args.n_points, damping=args.damping,
                                law=json_arg(args.law, "--law"), format=fmt)
    return _plot_or_table(args, fmt, out, render_frequency_response)


def cmd_time_response(fx: Any, args: argparse.Namespace) -> int:
    fmt = output_format(args.format, args.output, ("json", "svg", "png"), "json")
    if args.gust is not None and args.step is not None:
        raise UsageError("--gust: give either --step or --gust, not both")
    if args.gust is not None:
        inp = {"type": "gust", "amplitude": args.gust[0], "duration": args.gust[1]}
    else:
        surface, amplitude = args.step if args.step is not None else (0, 1.0)
        if not float(surface).is_integer() or surface < 0:
            raise UsageError(f"--step: the surface index must be a whole number >= 0, got {surface:g}")
        inp = {"type": "step", "surface": int(surface), "amplitude": amplitude}
    out = fx.time_response(args.id, assignments(args.set, "--set"), args.q, args.v, input=inp, t_end=args.t_end,
                           n_steps=args.n_steps, loop=args.loop, law=json_arg(args.law, "--law"), damping=args.damping,
                           format=fmt)
    return _plot_or_table(args, fmt, out, render_time_response)


def register(c: Commands) -> None:
    q = c.command("flutter", cmd_flutter, "Flutter and divergence crossings of an actual case.", [c.variation, c.flight])
    q.add_argument("id")
    q.add_argument("--q-rtol", type=float)

    q = c.command("root-locus", cmd_root_locus, "Root-locus branches vs q (table, JSON, SVG or PNG).",
                  [c.variation, c.flight])
    q.add_argument("id")
    q.add_argument("--format", choices=("json", "svg", "png"), help="Default: from -o's suffix, else a table.")
    q.add_argument("-o", "--output", help="Write the result to this file.")
    q.add_argument("--plot", choices=("root_locus", "vg"), default="root_locus")
    q.add_argument("--symbol-every", type=float, help="Plot symbols every delta-q.")
    q.add_argument("--include-lags", action="store_true")

    q = c.command("state-space", cmd_state_space, "Eq. 14 system matrix A (and B) at (q, V).", [c.variation])
    q.add_argument("id")
    q.add_argument("--q", type=float, required=True, help="Dynamic pressure.")
    q.add_argument("--v", type=float, required=True, help="Velocity.")
    q.add_argument("--damping", choices=("GB_ba", "GB_b"), default="GB_ba")
    q.add_argument("--format", choices=("json", "npz"), help="Default: npz for an -o file ending .npz, else a table.")
    q.add_argument("-o", "--output")

    def at_flight_point(q: argparse.ArgumentParser) -> None:
        q.add_argument("id")
        q.add_argument("--q", type=float, required=True, help="Dynamic pressure.")
        q.add_argument("--v", type=float, required=True, help="Velocity.")
        q.add_argument("--damping", choices=("GB_ba", "GB_b"), default="GB_ba")
        q.add_argument("--law", help='Control law as JSON (or @file), e.g. \'{"gain": [[-1.0]]}\' (default the model\'s).')
        q.add_argument("--format", choices=("json", "svg", "png"), help="Default: from -o's suffix, else a table.")
        q.add_argument("-o", "--output")

    q = c.command("freq-response", cmd_frequency_response,
                  "Open-loop responses, commands to sensors, and the loop margins at (q, V).", [c.variation])
    at_flight_point(q)
    q.add_argument("--omega-range", type=float, nargs=2, default=(0.1, 1000.0), metavar=("W_MIN", "W_MAX"),
                   help="Frequencies in rad/s (default 0.1 1000).")
    q.add_argument("--n-points", type=int, default=400)

    q = c.command("time-response", cmd_time_response,
                  "Sensors and surface deflections after a command step or a 1 - cos gust at (q, V).", [c.variation])
    at_flight_point(q)
    q.add_argument("--loop", choices=("open", "closed"), default="closed")
    q.add_argument("--step", type=float, nargs=2, metavar=("SURFACE", "AMPLITUDE"),
                   help="Command step on a surface (0-based), default surface 0, amplitude 1.")
    q.add_argument("--gust", type=float, nargs=2, metavar=("AMPLITUDE", "DURATION"),
                   help="1 - cos gust of this velocity amplitude and duration (s).")
    q.add_argument("--t-end", type=float, default=2.0, help="Seconds simulated (default 2).")
    q.add_argument("--n-steps", type=int, default=1000)

    q = c.command("sweep", cmd_sweep, "Frequencies (and flutter) over a 1-D or 2-D parameter grid.", [c.flight])
    q.add_argument("id")
    q.add_argument("--param", action="append", required=True, metavar="NAME=GRID",
                   help="NAME=START:STOP:N[:log] or NAME=V1,V2,... (once or twice).")
    q.add_argument("--fixed", action="append", metavar="NAME=VALUE", help="Hold another parameter at this value.")
    q.add_argument("--flutter", action="store_true", help="Also locate flutter per point (give the flight conditions).")
    q.add_argument("--no-frequencies", action="store_true")
    q.add_argument("--n-modes", type=int)
    q.add_argument("--job", action="store_true", help="Run as a background job (any size), with progress on stderr.")
    q.add_argument("--timeout", type=float, default=1800.0, help="Seconds to wait for a --job sweep.")
    q.add_argument("--format", choices=("json", "csv", "svg", "png"), help="Default: from -o's suffix, else a table.")
    q.add_argument("-o", "--output")
