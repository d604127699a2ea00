"""``aaal dry-run``: the whole flight against the stub world (the README's main command)."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from pathlib import Path

from aaal_flight.resources import arg_type

STUB_DROPPED_WARN_S = 0.1  # simulated time the stub may skip before a run is flagged


def _kinds(section: str) -> list[str]:
    """Every kind the controller config accepts for ``estimator``/``compensator``: the CLI
    offers all of them (issue 17), read from the config so the two cannot drift."""
    import dataclasses
    import typing

    from aaal_flight.core.config import CompensatorConfig, EstimatorConfig

    cls = {"estimator": EstimatorConfig, "compensator": CompensatorConfig}[section]
    hints = typing.get_type_hints(cls)
    kind = next(f for f in dataclasses.fields(cls) if f.name == "kind")
    return list(typing.get_args(hints[kind.name]))


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "dry-run", help="fly one landing against the stub PX4 vehicles (MAVLink + Zenoh)",
        description="Start the stub world (follower + carrier), fly the carrier's trajectory "
        "through MAVLink, run the flight app against it, land; print the summary and the log "
        "path, write the report plots. Exit 0 when the follower landed.")
    p.add_argument("--source", choices=["mocap", "camera"], default="mocap",
                   help="pose source (default mocap)")
    p.add_argument("--estimator", choices=_kinds("estimator"), default=None,
                   help="carrier estimator (default: the config's, kf)")
    p.add_argument("--compensator", choices=_kinds("compensator"), default=None,
                   help="disturbance compensator (default: the config's, shc)")
    p.add_argument("--trajectory", choices=["circle", "figure_eight", "hover"],
                   default="circle")
    p.add_argument("--omega-rad-s", type=float, default=0.6,
                   help="carrier angular rate (default 0.6, the thesis' arena value)")
    p.add_argument("--radius-m", type=float, default=1.0)
    p.add_argument("--camera-latency-ms", type=float, default=50.0,
                   help="camera source: each frame reaches the app this long after its "
                        "capture (default 50, like a real camera and driver)")
    p.add_argument("--config", default=None, type=arg_type("config"),
                   help="flight config TOML or shipped name (default: dry_run, configs/"
                        "dry_run.toml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a flight-config key (repeatable)")
    p.add_argument("--log-dir", default="logs", help="where the flight log goes (default logs)")
    p.add_argument("--no-report", action="store_true", help="do not write the report plots")
    p.add_argument("--json", action="store_true",
                   help="print the result as one JSON object (the keys of aaal sim --json)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from aaal_flight.commands.fly import print_result
    from aaal_flight.harness.dry_run import DEFAULT_CONFIG, DryRunError, DryRunOptions, dry_run

    opts = DryRunOptions(source=args.source, estimator=args.estimator,
                         compensator=args.compensator, trajectory=args.trajectory,
                         omega_rad_s=args.omega_rad_s, radius_m=args.radius_m,
                         camera_latency_s=args.camera_latency_ms / 1e3,
                         config=args.config or str(DEFAULT_CONFIG),
                         overrides=tuple(args.overrides), log_dir=args.log_dir)

    def progress(text: str) -> None:
        print(f"[dry-run] {text}", file=sys.stderr, flush=True)

    try:
        res = asyncio.run(dry_run(opts, progress))
    except DryRunError as exc:
        print(f"aaal dry-run: {exc}", file=sys.stderr)
        return 3
    flight = res.flight
    dropped = float(res.stub.get("dropped_s") or 0.0)
    if dropped > STUB_DROPPED_WARN_S:
        progress(f"warning: the stub world skipped {dropped:.2f} s of simulated time "
                 f"({res.stub.get('overruns')} overruns: this machine is CPU-starved); its "
                 "vehicles fell behind the app's clock, so this run says little about the app")
    if res.loaded and res.machine is not None:
        progress(f"warning: other work took {res.machine.foreign_cores:.2f} of this machine's "
                 f"{res.machine.cores} cores during the run (this run: "
                 f"{res.machine.own_cores:.2f}); a real-time dry run starved of CPU says "
                 "little about the app")
    if not args.no_report and flight.ticks > 0:
        from aaal_flight.log.report import write_report
        from aaal_flight.resources import MissingExtra
        try:
            from aaal_flight.harness.dry_run import PX4_ULOG
            ulog = Path(flight.log_dir) / PX4_ULOG
            paths = write_report(flight.log_dir, ulog=ulog if ulog.exists() else None)
            progress(f"report: {paths[0].parent}")
        except MissingExtra as exc:  # a flight computer without the plots extra
            progress(f"report not written: {exc}")
    if args.json:
        print(json.dumps(res.as_dict()))
    else:
        print_result(flight, False)
        print(f"  carrier          {res.carrier.get('outcome', '?')}")
    return 0 if flight.landed else 1
