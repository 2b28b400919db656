"""``fictus model|freq|validate``: model definitions, builds and per-variation frequency queries."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from app.cli.args import EXIT_OK, Commands, UsageError, assignments, parse_grid
from app.cli.output import DEFAULT_TABLE_MODES, Progress, case_text, emit, key_values, list_command, num, table

from app.cli.jobs import render_job


def render_model(m: Any) -> str:
    pairs: list[tuple[str, Any]] = [("model", m.id), ("name", m.name or "-"), ("status", f"{m.status} (build {m.build_version})")]
    if m.job is not None:
        pairs.append(("job", f"{m.job.id} {m.job.status}, {m.job.progress_stage or '-'} {m.job.progress_percent:.0f}%"))
    if m.error:
        pairs.append(("error", m.error))
    d = m.definition
    pairs.append(("source", m.structure_id or d.get("modal_basis_id") or "-"))
    s = m.summary or {}
    basic = s.get("basic") or d.get("basic") or {}
    nominal = s.get("nominal") or {v["name"]: v.get("nominal") for v in d.get("variations", [])}
    if m.parameters:
        unit = {v["name"]: f" {v['units']}" if v.get("units") else "" for v in d.get("variations", [])}
        pairs.append(("parameters", ", ".join(f"{p} (basic {num(basic.get(p, nominal.get(p)))}{unit.get(p, '')}, "
                                              f"nominal {num(nominal.get(p))}{unit.get(p, '')})" for p in m.parameters)))
    pairs.append(("n_modes", str(d.get("n_modes", s.get("n_modes", "-")))))
    if s.get("aero"):
        a = s["aero"]
        pairs.append(("aero", f"{a.get('dataset_id')}: {a.get('method')}, {a.get('n_aero_states')} lag states, "
                              f"k {num(a['k'][0])}..{num(a['k'][-1])}, worst rms fit error {num(a.get('fit_rms_error_max'), 3)}"))
    out = key_values(pairs)
    f = m.basic_frequencies_hz
    if f.size:
        err = s.get("basic_error_estimate") or [None] * f.size
        fict = set(m.fictitious_modes)
        rows = [[i + 1, f[i], 2 * math.pi * f[i], err[i], "fictitious" if i in fict else ""] for i in range(f.size)]
        out += "\n\nbasic modes (Eq. 9)\n" + table(["mode", "f (Hz)", "omega (rad/s)", "error estimate", "note"], rows)
    return out


def render_frequencies(fr: Any) -> str:
    n_cases, n_modes = fr.frequency_hz.shape
    if n_cases == 1:
        head = f"case: {case_text(dict(zip(fr.parameters, fr.values[0].tolist())))}"
        rows = [[i + 1, fr.frequency_hz[0, i], fr.omega_rad_s[0, i], fr.error_estimate[0, i],
                 "flagged" if fr.flagged[0, i] else ""] for i in range(n_modes)]
        foot = f"\nflagged: error estimate above {num(fr.error_threshold)}" if fr.flagged.any() else ""
        return head + "\n" + table(["mode", "f (Hz)", "omega (rad/s)", "error estimate", "note"], rows) + foot
    m = min(n_modes, DEFAULT_TABLE_MODES)
    rows = [[*fr.values[c].tolist(), *fr.frequency_hz[c, :m].tolist()] for c in range(n_cases)]
    return table([*fr.parameters, *[f"f{i + 1} (Hz)" for i in range(m)]], rows)


def _wait_model(fx: Any, model_id: str, timeout: float) -> Any:
    with Progress(f"build {model_id}") as bar:
        return fx.wait_for_model(model_id, timeout=timeout, poll=0.3, progress_callback=bar)


def cmd_model_create(fx: Any, args: argparse.Namespace) -> int:
    text = sys.stdin.read() if args.definition == "-" else Path(args.definition).read_text()
    try:
        definition = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"definition: {args.definition} is not valid JSON ({exc.msg}, line {exc.lineno})") from None
    m = fx.create_model(definition)
    if args.wait and not m.ready:
        m = _wait_model(fx, m.id, args.timeout)
    emit(args, m.raw, render_model(m))
    return EXIT_OK


def cmd_model_show(fx: Any, args: argparse.Namespace) -> int:
    m = fx.get_model(args.id)
    emit(args, m.raw, render_model(m))
    return EXIT_OK


def cmd_model_wait(fx: Any, args: argparse.Namespace) -> int:
    m = _wait_model(fx, args.id, args.timeout)
    emit(args, m.raw, render_model(m))
    return EXIT_OK


def cmd_freq(fx: Any, args: argparse.Namespace) -> int:
    batch = None
    if args.batch:
        batch = {}
        for spec in args.batch:
            name, vals = parse_grid(spec)
            batch[name] = vals
        if args.set:
            raise UsageError("--batch: give either --set (one case) or --batch (columns), not both")
    fr = fx.frequencies(args.id, None if batch else assignments(args.set, "--set"), batch=batch, n_modes=args.n_modes,
                        error_threshold=args.error_threshold)
    emit(args, fr.raw, render_frequencies(fr))
    return EXIT_OK


def cmd_validate(fx: Any, args: argparse.Namespace) -> int:
    bar = None if args.no_wait else Progress("validation")
    try:
        job = fx.validate(args.id, assignments(args.set, "--set"), n_modes=args.n_modes, wait=not args.no_wait,
                          timeout=args.timeout, poll=0.3, progress_callback=bar)
    finally:
        if bar is not None:
            bar.close()
    emit(args, job.raw, render_job(job))
    return EXIT_OK


def register(c: Commands) -> None:
    md = c.group("model", "Reduced fictitious-mass models.")
    q = c.leaf(md, "create", cmd_model_create, "Define a model from a JSON definition file ('-' for stdin).")
    q.add_argument("definition")
    q.add_argument("--wait", action="store_true", help="Wait for the build, with progress on stderr.")
    q.add_argument("--timeout", type=float, default=600.0, help="Seconds to wait (default 600).")
    c.leaf(md, "show", cmd_model_show, "Status, progress and build summary of a model.").add_argument("id")
    q = c.leaf(md, "wait", cmd_model_wait, "Wait for a model build, with progress on stderr.")
    q.add_argument("id")
    q.add_argument("--timeout", type=float, default=600.0)
    q = c.listing(md, list_command("list_models", ("id", "name", "status", "build_version", "structure_id")), "List models.")
    q.add_argument("--status", choices=("queued", "building", "ready", "failed"))

    q = c.command("freq", cmd_freq, "Natural frequencies of actual cases (Eqs. 16, 17, 23).", [c.variation])
    q.add_argument("id", help="Model id.")
    q.add_argument("--batch", action="append", metavar="NAME=GRID",
                   help="Column of cases, NAME=V1,V2,... or NAME=START:STOP:N[:log] (repeatable, same length).")
    q.add_argument("--n-modes", type=int)
    q.add_argument("--error-threshold", type=float)

    q = c.command("validate", cmd_validate, "Compare the FM model with a direct full-order solution.", [c.variation])
    q.add_argument("id")
    q.add_argument("--n-modes", type=int)
    q.add_argument("--no-wait", action="store_true", help="Print the queued job and return.")
    q.add_argument("--timeout", type=float, default=600.0)
