"""``aaal carrier``: fly the carrier's trajectory (circle, figure-eight, line, hover, vertical)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import sys

KINDS = {"circle": "circle", "figure-eight": "figure_eight", "line": "line", "hover": "hover",
         "vertical": "vertical"}
EXIT_LANDED, EXIT_ABORTED, EXIT_REFUSED = 0, 1, 2


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "carrier", help="fly the carrier's trajectory through PX4 offboard and land",
        description="Connect to the carrier's PX4, check the trajectory against the fence and "
                    "the vehicle's tilt/speed limits (refused before take-off, exit 2), arm, "
                    "take off, go to the start point, ramp ω up smoothly, fly with offboard "
                    "position+velocity+acceleration setpoints, ramp down and land at the end "
                    "(--duration-s) or on the ground link's 'land'. An abort (operator, "
                    "geofence, tracking error, stale telemetry) leaves the carrier in Hold "
                    "(exit 1). Positions are arena ENU metres, the PX4 local frame.")
    p.add_argument("--connect", default="udpin://127.0.0.1:14541",
                   help="MAVSDK connection URL (default udpin://127.0.0.1:14541, the carrier's)")
    p.add_argument("--system-id", type=int, default=2,
                   help="the carrier's MAVLink system id (its MAV_SYS_ID; default 2, the stub "
                        "world's carrier): the link takes no other autopilot")
    p.add_argument("--trajectory", choices=sorted(KINDS), default="circle")
    p.add_argument("--radius-m", type=float, default=1.0,
                   help="circle radius / figure-eight half-width (default 1)")
    p.add_argument("--omega-rad-s", type=float, default=0.6,
                   help="angular rate after the ramp (default 0.6)")
    p.add_argument("--altitude-m", type=float, default=1.5,
                   help="flight altitude of the carrier (centre height; default 1.5)")
    p.add_argument("--center-m", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                   help="circle/figure-eight centre, line start, hover point (default 0 0)")
    p.add_argument("--ramp-s", type=float, default=5.0,
                   help="ω ramps linearly from 0 over this time (default 5)")
    p.add_argument("--duration-s", type=float, default=None,
                   help="trajectory time from the ramp's start until landing "
                        "(default: ramp + one period; a line: its length)")
    p.add_argument("--yaw-rad", type=float, default=0.0, help="constant heading, ENU")
    p.add_argument("--amplitude-m", type=float, default=0.2, help="vertical: amplitude")
    p.add_argument("--heading-rad", type=float, default=0.0,
                   help="line: direction of travel from east, counter-clockwise")
    p.add_argument("--speed-m-s", type=float, default=0.5, help="line: cruise speed")
    p.add_argument("--length-m", type=float, default=3.0, help="line: length")
    p.add_argument("--config", default=None,
                   help="TOML with the flight settings (rates, tolerances, [limits], [fence]); "
                        "a [carrier_flight] table or a bare one")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a flight setting, e.g. "
                   "--set fence.x_max_m=4 (repeatable)")
    p.add_argument("--ground-config", default=None,
                   help="TOML with the ground link's [ground] table: publish state and events, "
                        "take start/land/abort from the operator")
    p.add_argument("--wait-start", action="store_true",
                   help="hold at the start point until the ground link's start_landing")
    p.add_argument("--check-only", action="store_true",
                   help="only check the trajectory; do not connect")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def trajectory_from_args(args: argparse.Namespace):
    from mocap.scene.trajectory import CarrierConfig
    return CarrierConfig(
        kind=KINDS[args.trajectory],
        center_enu_m=(float(args.center_m[0]), float(args.center_m[1]), float(args.altitude_m)),
        yaw_rad=args.yaw_rad, radius_m=args.radius_m, amplitude_m=args.amplitude_m,
        omega_rad_s=args.omega_rad_s, ramp_s=args.ramp_s, heading_rad=args.heading_rad,
        speed_m_s=args.speed_m_s, length_m=args.length_m)


def flight_config_from_args(args: argparse.Namespace):
    from aaal_flight.carrier.plan import CarrierFlightConfig
    from mocap.base.tomlconf import apply_overrides, build, read_toml
    source = args.config or "--set"
    table = read_toml(args.config) if args.config else {}
    table = table.get("carrier_flight", table)
    table = apply_overrides(table, args.overrides)
    return build(CarrierFlightConfig, table, source=source)


def _ground_from_args(path: str):
    from aaal_flight.ground.config import GroundLinkConfig
    from aaal_flight.ground.link import GroundLink
    from mocap.base.tomlconf import build, read_toml
    table = read_toml(path)
    return GroundLink(build(GroundLinkConfig, table.get("ground", table), source=path))


def _print(res, as_json: bool) -> None:
    if as_json:
        print(json.dumps(res.to_json()))
        return
    if res.outcome == "refused":
        print("aaal carrier: trajectory refused before take-off:", file=sys.stderr)
        for p in res.problems:
            print(f"  - {p}", file=sys.stderr)
        return
    line = f"carrier {res.outcome}: {res.reason}; flew {res.flown_s:.1f} s, " \
           f"{res.setpoints_sent} setpoints"
    if math.isfinite(res.tracking_rms_m):
        line += (f", tracking error rms {res.tracking_rms_m * 100:.1f} cm "
                 f"(max {res.tracking_max_m * 100:.1f} cm) after the ramp")
    print(line, file=sys.stdout if res.outcome == "landed" else sys.stderr)


def _exit_code(outcome: str) -> int:
    return {"landed": EXIT_LANDED, "refused": EXIT_REFUSED}.get(outcome, EXIT_ABORTED)


def run(args: argparse.Namespace) -> int:
    from aaal_flight.carrier.flight import FlightResult
    from aaal_flight.carrier.plan import validate_trajectory

    try:
        traj = trajectory_from_args(args)
    except (TypeError, ValueError) as exc:
        print(f"aaal carrier: bad trajectory: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    cfg = flight_config_from_args(args)
    problems = validate_trajectory(traj, cfg, args.duration_s)
    if problems or args.check_only:
        res = FlightResult("refused" if problems else "checked",
                           "trajectory refused before take-off" if problems
                           else "trajectory may fly", tuple(problems))
        if args.json:
            _print(res, True)
        elif problems:
            _print(res, False)
        else:
            print("trajectory ok: inside the fence, within the tilt and speed limits")
        return EXIT_REFUSED if problems else 0
    ground = _ground_from_args(args.ground_config) if args.ground_config else None
    if args.wait_start and ground is None:
        print("aaal carrier: --wait-start needs --ground-config (the start comes from the "
              "ground link)", file=sys.stderr)
        return EXIT_REFUSED
    res = asyncio.run(_fly(args, traj, cfg, ground))
    _print(res, args.json)
    return _exit_code(res.outcome)


async def _fly(args, traj, cfg, ground):
    from aaal_flight.carrier.flight import FlightSignals, fly_carrier, serve_ground_commands
    from aaal_flight.edges.vehicle_link import VehicleLinkConfig

    signals = FlightSignals()
    if not args.wait_start:
        signals.start.set()
    tasks: list[asyncio.Task] = []
    on_state = on_event = None
    if ground is not None:
        tasks = [asyncio.create_task(ground.run(), name="ground-link"),
                 asyncio.create_task(serve_ground_commands(ground, signals),
                                     name="ground-commands")]
        on_state = ground.publish_telemetry

        def on_event(kind: str, text: str) -> None:
            ground.publish_event(kind, text)
    try:
        return await fly_carrier(VehicleLinkConfig(url=args.connect, system_id=args.system_id),
                                 traj, cfg,
                                 duration_s=args.duration_s, signals=signals,
                                 on_state=on_state, on_event=on_event)
    finally:
        if ground is not None:
            await asyncio.sleep(0.3)  # let the last events leave
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
