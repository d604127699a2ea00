"""``aaal fly CONFIG``: a real flight (or against any PX4 at the configured URL)."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys

from aaal_flight.resources import arg_type


def register(subparsers) -> None:
    p = subparsers.add_parser("fly", help="fly a landing on a real (or simulated) PX4",
                              description="Connect to PX4, check, take off, land on the "
                              "carrier; exit 0 when landed. Ctrl-C lands.")
    p.add_argument("config", type=arg_type("config"),
                   help="flight configuration: a TOML file or the name of a shipped one "
                        "(arena_mocap, camera_only, dry_run: see configs/)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set vehicle.url=serial:///dev/ttyACM0")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def print_result(result, as_json: bool) -> None:
    d = result.as_dict()
    if as_json:
        print(json.dumps(d))
        return
    print("landed" if result.landed else f"NOT landed: {result.reason}")
    for key, label, fmt in (("landing_time_s", "landing time", "{:.2f} s"),
                            ("touchdown_error_m", "touchdown error", "{:.3f} m"),
                            ("touchdown_vz_m_s", "touchdown v_z", "{:+.2f} m/s"),
                            ("max_tilt_deg", "max tilt", "{:.1f} deg"),
                            ("loop_period_p99_ms", "loop period p99", "{:.2f} ms")):
        if d.get(key) is not None:
            print(f"  {label:16s} {fmt.format(d[key])}")
    print(f"  supervisor       {d['supervisor_actions']}")
    print(f"  log              {d['log_dir']}")


def run(args: argparse.Namespace) -> int:
    from aaal_flight.follower.app import FlightApp
    from aaal_flight.follower.config import load_flight_config
    cfg = load_flight_config(args.config, args.overrides)
    result = asyncio.run(FlightApp(cfg).run())
    if cfg.log.report and result.ticks > 0:
        from aaal_flight.log.report import write_report
        write_report(result.log_dir)
    print_result(result, args.json)
    if not result.landed and not args.json:
        print(f"aaal fly: {result.reason}", file=sys.stderr)
    return 0 if result.landed else 1
