"""``fictus jobs``: background builds, validations and sweeps: status, waiting, downloads."""

from __future__ import annotations

import argparse
from typing import Any

from app.cli.args import EXIT_OK, Commands, output_format
from app.cli.output import Progress, case_text, emit, key_values, list_command, num, table

from app.cli.stability import emit_sweep


def render_job(j: Any) -> str:
    pairs = [("job", j.id), ("kind", j.kind), ("status", j.status), ("attempt", str(j.attempt)),
             ("progress", f"{j.progress_stage or '-'} {j.progress_percent:.0f}%"), ("model", j.model_id or "-")]
    if j.error:
        pairs.append(("error", j.error))
    for key in ("created_at", "started_at", "finished_at"):
        if j.raw.get(key):
            pairs.append((key.replace("_at", ""), str(j.raw[key])))
    out = key_values(pairs)
    res = j.result or {}
    if j.kind == "validate" and res.get("modes"):
        rows = [[r["mode"], r["fm_frequency_hz"], r["direct_frequency_hz"], r["error_percent"], r.get("error_estimate")]
                for r in res["modes"]]
        out += f"\n\nvalidation: {case_text(res.get('variation', {}))}, largest |error| {num(res.get('max_abs_error_percent'), 3)} %\n"
        out += table(["mode", "FM f (Hz)", "direct f (Hz)", "error (%)", "error estimate"], rows)
    elif j.kind == "sweep" and res.get("values") is not None:
        out += f"\n\nsweep of {', '.join(res.get('parameters', []))}: {len(res['values'])} points " \
               f"(fictus jobs download {j.id} --format csv)"
    return out


def cmd_jobs_show(fx: Any, args: argparse.Namespace) -> int:
    j = fx.get_job(args.id)
    emit(args, j.raw, render_job(j))
    return EXIT_OK


def cmd_jobs_wait(fx: Any, args: argparse.Namespace) -> int:
    with Progress(f"job {args.id}") as bar:
        j = fx.wait_for_job(args.id, timeout=args.timeout, poll=0.3, progress_callback=bar)
    emit(args, j.raw, render_job(j))
    return EXIT_OK


def cmd_jobs_download(fx: Any, args: argparse.Namespace) -> int:
    fmt = output_format(args.format, args.output, ("json", "csv", "svg", "png"), "json")
    args.n_modes = None
    emit_sweep(fx, args, fmt, fx.download(args.id, fmt))
    return EXIT_OK


def register(c: Commands) -> None:
    jb = c.group("jobs", "Background jobs: builds, validations, sweeps.")
    c.leaf(jb, "show", cmd_jobs_show, "Status, progress and result of a job.").add_argument("id")
    q = c.leaf(jb, "wait", cmd_jobs_wait, "Wait for a job, with progress on stderr.")
    q.add_argument("id")
    q.add_argument("--timeout", type=float, default=1800.0)
    q = c.leaf(jb, "download", cmd_jobs_download, "Download a sweep job's result.")
    q.add_argument("id")
    q.add_argument("--format", choices=("json", "csv", "svg", "png"))
    q.add_argument("-o", "--output")
    c.listing(jb, list_command("list_jobs", ("id", "kind", "status", "progress_stage", "progress_percent", "model_id")),
              "List jobs.")
