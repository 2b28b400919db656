"""``fictus``: the command-line client of the Fictus API.

Every subcommand maps to one :class:`app.client.FictusClient` method; each command
group lives in its own module of this package (uploads, models, stability, jobs,
rfa, example), and this module only assembles the parser and runs it::

    fictus example export DIR        # M.npz, K.npz, labels.json, gaf.npz of the bundled example

    fictus structure upload M.npz K.npz [--labels labels.json] [--units '{"mass":"kg"}']
    fictus aero upload gaf.npz --mach 0 --semichord 0.15 --convention eq14 --basis physical
    fictus model create def.json [--wait]
    fictus model show md_...
    fictus freq md_... --set k_theta=16.45
    fictus flutter md_... --set k_theta=16.45 --density 1.225 --v-range 1 110 [--method pk]
    fictus root-locus md_... --set k_theta=16.45 --density 1.225 --v-range 1 110 --format svg -o locus.svg
    fictus sweep md_... --param k_theta=14:9870:40:log --flutter --density 1.225 --v-range 1 110 [--job] [-o s.csv]
    fictus state-space md_... --q 1000 --v 40 -o A.npz
    fictus jobs show job_...

Output is a human-readable table with units by default; ``--json`` (or
``--format json``) prints the service's JSON on stdout and nothing else there (progress and messages go to
stderr).  Connection settings: ``--url`` / ``--api-key``, else
``FICTUS_URL`` / ``FICTUS_API_KEY``, else the configuration file
(``$FICTUS_CONFIG`` or ``~/.config/fictus/config.toml``).

Exit status: 0 success, 1 error reported by the service (or a failed or
timed-out job, or no connection), 2 usage error.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from app import __version__
from app.cli import example, jobs, models, rfa, stability, uploads
from app.cli.args import EXIT_API, EXIT_OK, EXIT_USAGE, Commands, UsageError, common_opts
from app.cli.output import emit, key_values

GROUPS = (uploads, models, stability, jobs, rfa, example)
"""Command-group modules, in the order ``fictus --help`` lists them."""


def cmd_health(fx: Any, args: argparse.Namespace) -> int:
    d = fx.health()
    emit(args, d, key_values([("url", fx.base_url), *((k, str(v)) for k, v in d.items())]))
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fictus", parents=[common_opts(False)],
                                description="Command-line client of the Fictus aeroelastic structural-variation service.",
                                epilog="Exit status: 0 ok, 1 API error, 2 usage error.")
    p.add_argument("--version", action="version", version=f"fictus {__version__}")
    c = Commands(p.add_subparsers(dest="command", required=True, metavar="COMMAND"))
    for group in GROUPS:
        group.register(c)
    c.command("health", cmd_health, "Check that the service answers.")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``fictus``; returns the exit status (argparse exits 2 itself on malformed options)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from app.client import FictusClient, FictusError

    if getattr(args, "offline", False):
        try:
            return int(args.func(None, args))
        except UsageError as exc:
            parser.exit(EXIT_USAGE, f"fictus: error: {exc}\n")
        except OSError as exc:
            print(f"fictus: error: {exc}", file=sys.stderr)
            return EXIT_USAGE

    try:
        fx = FictusClient(args.url, args.api_key, timeout=args.http_timeout)
    except ValueError as exc:
        print(f"fictus: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        with fx:
            return int(args.func(fx, args))
    except UsageError as exc:
        parser.exit(EXIT_USAGE, f"fictus: error: {exc}\n")
    except FictusError as exc:
        msg = f"fictus: error: {exc}"
        if exc.status == 401:
            msg += "\n  (give the key with --api-key, FICTUS_API_KEY or api_key in the config file; it is sent as X-API-Key)"
        for e in exc.errors[1:]:
            msg += f"\n  also: {e.get('field')}: {e.get('message')}"
        print(msg, file=sys.stderr)
        return EXIT_API
    except TimeoutError as exc:
        print(f"fictus: error: {exc}", file=sys.stderr)
        return EXIT_API
    except ValueError as exc:
        print(f"fictus: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        return EXIT_OK
    except OSError as exc:
        print(f"fictus: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
