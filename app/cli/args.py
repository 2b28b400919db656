"""Argument parsing shared by the ``fictus`` command groups.

Exit codes, the usage error, NAME=VALUE and grid parsing, the flight-condition
options and the :class:`Commands` helper every command group registers through.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_API, EXIT_USAGE = 0, 1, 2

Handler = Callable[[Any, argparse.Namespace], int]
"""A subcommand: called with the client and the parsed arguments, returns the exit status."""


class UsageError(Exception):
    """A command line that parsed but cannot be carried out as given."""


def number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise UsageError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise UsageError(f"{what}: {text!r} is not finite")
    return v


def assignments(items: Sequence[str] | None, option: str) -> dict[str, float]:
    """``NAME=VALUE`` pairs as a variation dict."""
    out: dict[str, float] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise UsageError(f"{option}: expected NAME=VALUE, got {item!r}")
        out[name.strip()] = number(value, f"{option} {name.strip()}")
    return out


def parse_grid(spec: str) -> tuple[str, list[float]]:
    """A sweep grid ``NAME=START:STOP:N[:log]``, ``NAME=V1,V2,...`` or ``NAME=V``.

    Examples
    --------
    >>> parse_grid("k_theta=10:1000:3:log")
    ('k_theta', [10.0, 100.0, 1000.0])
    >>> parse_grid("m=1,2.5")
    ('m', [1.0, 2.5])
    """
    name, sep, rest = spec.partition("=")
    name = name.strip()
    if not sep or not name or not rest:
        raise UsageError(f"--param: expected NAME=START:STOP:N[:log] or NAME=V1,V2,..., got {spec!r}")
    if ":" in rest:
        parts = rest.split(":")
        if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] not in ("log", "lin")):
            raise UsageError(f"--param {name}: expected START:STOP:N[:log], got {rest!r}")
        lo, hi = number(parts[0], f"--param {name} start"), number(parts[1], f"--param {name} stop")
        try:
            n = int(parts[2])
        except ValueError:
            raise UsageError(f"--param {name}: the number of points {parts[2]!r} is not an integer") from None
        if n < 1:
            raise UsageError(f"--param {name}: needs at least one point")
        log = len(parts) == 4 and parts[3] == "log"
        if log and not (lo > 0 and hi > 0):
            raise UsageError(f"--param {name}: a log grid needs positive start and stop")
        import numpy as np

        return name, (np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)).tolist()
    return name, [number(v, f"--param {name}") for v in rest.split(",")]


def flight_conditions(args: argparse.Namespace, required: bool = True) -> dict[str, Any] | None:
    from app.client import matched, nonmatched

    given = any(getattr(args, a, None) is not None for a in ("density", "velocity", "v_range", "q_range"))
    if not given:
        if required:
            raise UsageError("flight: give --density with --v-range or --q-range (matched), "
                             "or --velocity with --q-range (nonmatched)")
        return None
    if args.density is not None and args.velocity is not None:
        raise UsageError("flight: give either --density (matched) or --velocity (nonmatched), not both")
    try:
        if args.density is not None:
            return matched(args.density, V_range=args.v_range, q_range=args.q_range, n_points=args.n_points)
        if args.velocity is not None:
            if args.v_range is not None:
                raise UsageError("--v-range: only for matched conditions (--density)")
            if args.q_range is None:
                raise UsageError("--q-range: nonmatched conditions (--velocity) need --q-range")
            return nonmatched(args.velocity, args.q_range, n_points=args.n_points)
    except ValueError as exc:
        raise UsageError(str(exc).replace("V_range", "--v-range").replace("q_range", "--q-range")) from None
    raise UsageError("flight: --v-range/--q-range need --density (matched) or --velocity (nonmatched)")


def output_format(explicit: str | None, output: str | None, allowed: Sequence[str], default: str) -> str:
    """The output format: ``--format``, else the ``-o`` file suffix, else ``default``."""
    if explicit:
        return explicit
    if output:
        suffix = Path(output).suffix.lower().lstrip(".")
        if suffix in allowed:
            return suffix
    return default


def json_arg(text: str | None, option: str) -> Any:
    if text is None:
        return None
    src = text
    if text.startswith("@"):
        src = Path(text[1:]).read_text()
    try:
        return json.loads(src)
    except json.JSONDecodeError as exc:
        raise UsageError(f"{option}: not valid JSON ({exc.msg})") from None


def common_opts(sub_default: bool) -> argparse.ArgumentParser:
    """Connection and output options, accepted before or after the subcommand."""
    p = argparse.ArgumentParser(add_help=False)
    d = (lambda v: argparse.SUPPRESS) if sub_default else (lambda v: v)  # noqa: E731
    p.add_argument("--url", default=d(None), help="Service URL (else FICTUS_URL or the config file).")
    p.add_argument("--api-key", default=d(None), help="API key (else FICTUS_API_KEY or the config file).")
    p.add_argument("--http-timeout", dest="http_timeout", type=float, default=d(None), metavar="S",
                   help="Per-request timeout in seconds.")
    p.add_argument("--json", action="store_true", default=d(False), help="Machine-readable JSON on stdout.")
    return p


def variation_opts() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="Variation value of the actual case (repeatable); others keep their basic values.")
    return p


def flight_opts() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("flight conditions")
    g.add_argument("--density", type=float, help="Matched: fixed air density.")
    g.add_argument("--velocity", type=float, help="Nonmatched: fixed velocity.")
    g.add_argument("--v-range", type=float, nargs=2, metavar=("V_MIN", "V_MAX"), help="Matched velocity range.")
    g.add_argument("--q-range", type=float, nargs=2, metavar=("Q_MIN", "Q_MAX"), help="Dynamic pressure range.")
    g.add_argument("--n-points", type=int, help="Initial grid points (crossings are refined).")
    g.add_argument("--method", choices=("state_space", "pk"), default="state_space",
                   help="Eq. 14 root locus (default) or p-k on the tabulated GAFs.")
    g.add_argument("--damping", choices=("GB_ba", "GB_b"), default="GB_ba", help="Eq. 21 (default) or Eq. 15 damping.")
    return p


class Commands:
    """Adds command groups and commands to the ``fictus`` parser with the shared option sets.

    Every command accepts the connection/output options (``common``) after its
    name; ``variation`` adds ``--set`` and ``flight`` the flight conditions.
    """

    def __init__(self, sub: argparse._SubParsersAction) -> None:
        self.sub = sub
        self.common = common_opts(True)
        self.variation = variation_opts()
        self.flight = flight_opts()

    def group(self, name: str, help_: str) -> argparse._SubParsersAction:
        """A command group (``fictus NAME ACTION ...``)."""
        g = self.sub.add_parser(name, help=help_, parents=[self.common])
        return g.add_subparsers(dest="action", required=True, metavar="ACTION")

    def leaf(self, parent: argparse._SubParsersAction, name: str, fn: Handler, help_: str,
             parents: Sequence[argparse.ArgumentParser] = ()) -> argparse.ArgumentParser:
        """One action of a group."""
        q = parent.add_parser(name, help=help_, description=help_, parents=[self.common, *parents])
        q.set_defaults(func=fn)
        return q

    def listing(self, parent: argparse._SubParsersAction, fn: Handler, help_: str) -> argparse.ArgumentParser:
        """The group's ``list`` action, with ``--limit``."""
        q = self.leaf(parent, "list", fn, help_)
        q.add_argument("--limit", type=int, default=None, help="At most this many items (default: all).")
        return q

    def command(self, name: str, fn: Handler, help_: str,
                parents: Sequence[argparse.ArgumentParser] = ()) -> argparse.ArgumentParser:
        """A top-level command (``fictus NAME ...``)."""
        return self.leaf(self.sub, name, fn, help_, parents)
