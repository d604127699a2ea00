"""``aaal report LOG``: the thesis-style plots of a flight log directory."""

from __future__ import annotations

import argparse
import json
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser("report", help="plot a flight log (tracking error, logic state, "
                              "top view, commands, supervisor)",
                              description="Render PNG plots of a flight log directory "
                              "(the one `aaal fly` / `aaal dry-run` prints).")
    p.add_argument("log", help="flight log directory (holds flight.mcap and meta.json)")
    p.add_argument("--out", default=None, help="output directory (default: LOG/report)")
    p.add_argument("--ulog", default=None, metavar="FILE",
                   help="PX4's own log of the flight (.ulg): px4_overlay.png puts it on the "
                   "flight log's time base (attitude setpoint vs attitude, thrust, EKF2 "
                   "position, mode and failsafes)")
    p.add_argument("--replay", dest="replay", action="append", default=None,
                   metavar="KEY=VALUE", help="also replay the flight with this change "
                   "(aaal replay --set) and draw flown vs replayed in replay.png (repeatable)")
    p.add_argument("--json", action="store_true", help="print the written paths as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from aaal_flight.log.report import write_report
    from mocap.base.tomlconf import ConfigError
    try:
        paths = write_report(args.log, args.out, ulog=args.ulog)
        if args.replay is not None:
            from aaal_flight.log.replay import replay
            from aaal_flight.log.report import write_replay_figure
            paths.append(write_replay_figure(args.log, replay(args.log, args.replay),
                                             args.out))
    except (FileNotFoundError, ValueError, ConfigError) as exc:
        print(f"aaal report: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps([str(p) for p in paths]))
    else:
        for p in paths:
            print(p)
    return 0
