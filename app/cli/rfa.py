"""``fictus rfa``: the fitted Eq. 13 rational approximation of a model and its plots."""

from __future__ import annotations

import argparse
import json
from typing import Any

from app.cli.args import EXIT_OK, Commands, UsageError, output_format
from app.cli.output import emit, jsonable, key_values, num, write_output


def cmd_rfa_show(fx: Any, args: argparse.Namespace) -> int:
    fmt = output_format(args.format, args.output, ("json", "npz"), "json")
    out = fx.rfa(args.id, fmt)
    if fmt == "npz":
        write_output(args, out, "npz")
        return EXIT_OK
    if args.output:
        write_output(args, json.dumps(out, default=jsonable).encode(), "json")
        return EXIT_OK
    pairs = [("method", str(out.get("method"))), ("weighting", str(out.get("weighting"))),
             ("aero states", str(out.get("n_aero_states"))), ("semichord", out.get("semichord")), ("mach", out.get("mach")),
             ("lag roots R", " ".join(num(x, 3) for x in out["R"]) if "R" in out else "-"),
             ("A0 (= Q_bb(0))", "x".join(map(str, out["A0"].shape)) if "A0" in out else "-"),
             ("D, E", f"{'x'.join(map(str, out['D'].shape))}, {'x'.join(map(str, out['E'].shape))}" if "D" in out else "-"),
             ("worst rms fit error", float(out["rms_error"].max()) if "rms_error" in out else None)]
    emit(args, out, key_values(pairs))
    return EXIT_OK


def cmd_rfa_plot(fx: Any, args: argparse.Namespace) -> int:
    fmt = output_format(args.format, args.output, ("svg", "png"), "svg")
    terms = []
    for t in args.terms.split(";"):
        try:
            i, j = (int(x) for x in t.split(","))
        except ValueError:
            raise UsageError(f"--terms: expected 'i,j;i,j' (0-based), got {args.terms!r}") from None
        terms.append((i, j))
    write_output(args, fx.rfa_plot(args.id, terms, fmt), fmt)
    return EXIT_OK


def register(c: Commands) -> None:
    rf = c.group("rfa", "The fitted Eq. 13 rational approximation of a model.")
    q = c.leaf(rf, "show", cmd_rfa_show, "Fitted matrices and fit errors (summary, JSON or .npz).")
    q.add_argument("id")
    q.add_argument("--format", choices=("json", "npz"))
    q.add_argument("-o", "--output")
    q = c.leaf(rf, "plot", cmd_rfa_plot, "Tabulated vs fitted GAF terms.")
    q.add_argument("id")
    q.add_argument("--terms", default="0,0", help="0-based terms 'i,j;i,j' (default 0,0).")
    q.add_argument("--format", choices=("svg", "png"))
    q.add_argument("-o", "--output")
