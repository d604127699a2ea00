"""``aaal preflight CONFIG``: the pre-flight checklist (nothing armed), or ``--restore LOG``."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys

from aaal_flight.resources import arg_type


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "preflight", help="check everything short of arming: PASS/FAIL with the reason",
        description="Connects to PX4 as the flight would (through the ev-bridge indoors) and "
        "checks link, PX4 parameters (EKF2 external vision, offboard loss, RC-loss exception, "
        "hover thrust, arming without GPS), EV rate, PX4's position against the mocap, home, "
        "the carrier body, the fence, battery, ground link and PX4's pre-arm checks. Exit 0 "
        "only when every check passes. Nothing is armed and no parameter is changed. "
        "--restore LOG writes back the PX4 parameters that flight changed.")
    p.add_argument("config", type=arg_type("config"), help="the flight configuration")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key")
    p.add_argument("--restore", metavar="LOG", default=None,
                   help="restore the PX4 parameters the flight logged in LOG changed")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from aaal_flight.edges.vehicle_link import VehicleLinkError
    from aaal_flight.follower.config import load_flight_config
    from aaal_flight.follower.preflight_checks import as_json, restore_params, run_checks
    cfg = load_flight_config(args.config, args.overrides)
    if args.restore is not None:
        try:
            now = asyncio.run(restore_params(cfg, args.restore))
        except (VehicleLinkError, OSError, TimeoutError) as exc:
            print(f"aaal preflight --restore: {exc}", file=sys.stderr)
            return 1
        if args.json:
            print(json.dumps({"restored": now}))
        else:
            for k, v in now.items():
                print(f"restored {k} = {v:g}")
        return 0
    results = asyncio.run(run_checks(cfg))
    if args.json:
        print(json.dumps(as_json(results)))
    else:
        for r in results:
            print(r.line())
    failed = [r.name for r in results if not r.ok]
    if failed and not args.json:
        print(f"aaal preflight: {len(failed)} check(s) failed: {', '.join(failed)}",
              file=sys.stderr)
    return 1 if failed else 0
