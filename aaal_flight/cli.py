"""The ``aaal`` command: one sub-command per module listed in :data:`COMMANDS`.

Each listed module defines ``register(subparsers)``, which adds its parser and sets
``func=run`` with ``run(args) -> int`` (the exit code). Modules are imported only when the
command line needs them, so ``aaal --help`` stays fast and one broken command cannot break
the others.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from aaal_flight.resources import MissingExtra
from mocap.base.tomlconf import ConfigError

# name → module; keep sorted by name.
COMMANDS: dict[str, str] = {
    "board": "aaal_flight.commands.board",
    "calibrate": "aaal_flight.commands.calibrate",
    "camera-check": "aaal_flight.commands.camera_check",
    "carrier": "aaal_flight.commands.carrier",
    "dry-run": "aaal_flight.commands.dry_run",
    "ev-bridge": "aaal_flight.commands.ev_bridge",
    "faults": "aaal_flight.commands.faults",
    "fly": "aaal_flight.commands.fly",
    "grid": "aaal_flight.commands.grid",
    "ground": "aaal_flight.commands.ground",
    "log": "aaal_flight.commands.log",
    "mocap-bridge": "aaal_flight.commands.mocap_bridge",
    "mocap-status": "aaal_flight.commands.mocap_status",
    "pad": "aaal_flight.commands.pad",
    "preflight": "aaal_flight.commands.preflight",
    "replay": "aaal_flight.commands.replay",
    "report": "aaal_flight.commands.report",
    "sim": "aaal_flight.commands.sim",
    "sweep": "aaal_flight.commands.sweep",
    "table": "aaal_flight.commands.table",
}


def version() -> str:
    """The installed distribution's version (the checkout's, in an editable install)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version
    try:
        return dist_version("aaal")
    except PackageNotFoundError:  # run from a bare source tree (PYTHONPATH)
        return "unknown (not installed)"


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="aaal",
        description="Autonomous air-to-air landing on a moving carrier (PX4, MAVSDK).",
    )
    parser.add_argument("--version", action="version", version=f"aaal {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name, help=f"(see aaal {name} --help)")
            continue
        importlib.import_module(module).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # Library code logs; the command line shows warnings and worse on stderr.
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    wanted = argv[0] if argv and argv[0] in COMMANDS else None
    # A full --help lists every command with its own help line.
    parser = build_parser(None if wanted is None else wanted)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"aaal {args.command}: configuration error: {exc}", file=sys.stderr)
        return 2
    except MissingExtra as exc:
        print(f"aaal {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"aaal {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
