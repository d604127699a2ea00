"""``aaal replay LOG``: a logged flight through the same closed-loop tick, offline."""

from __future__ import annotations

import argparse
import json
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "replay", help="feed a flight log's inputs through the closed loop again (--set: "
        "another estimator/compensator on the same flight)",
        description="Rebuild the flight's closed loop (controller + supervisor) from its "
        "meta.json, feed it the logged measurements and tick inputs in the order the flight "
        "did, and compare the setpoints with the logged ones. Without --set the largest "
        "difference is 0 (the replay is exact); with --set (e.g. "
        "controller.estimator.kind=aise) it shows what that loop would have commanded on the "
        "same inputs (open loop: the follower's logged path is what it flew). --set camera.… "
        "detects the logged frames again, exactly when they were logged as PNG "
        "(log.camera_format = \"png\"; docs/flight-log.md).")
    p.add_argument("log", help="flight log directory (holds flight.mcap and meta.json)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="change the flight's configuration, e.g. "
                   "--set controller.estimator.kind=aise (repeatable)")
    p.add_argument("--plot", action="store_true",
                   help="write LOG/report/replay.png: logged vs replayed tilt and thrust")
    p.add_argument("--json", action="store_true",
                   help="print {ticks, measurements, overrides, max_setpoint_diff, "
                   "setpoints_missing, redetected, redetect_mode, redetect_missing, "
                   "redetect_lossy} as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from aaal_flight.log.replay import replay
    from mocap.base.tomlconf import ConfigError
    try:
        res = replay(args.log, args.overrides, progress=sys.stderr.isatty())
    except (FileNotFoundError, ValueError, ConfigError) as exc:
        print(f"aaal replay: {exc}", file=sys.stderr)
        return 2
    out = res.as_dict()
    if args.plot:
        from aaal_flight.log.report import write_replay_figure
        out["figure"] = str(write_replay_figure(args.log, res))
    if args.json:
        print(json.dumps(out))
    else:
        what = ", ".join(args.overrides) or "the flight's own configuration"
        print(f"replayed {res.ticks} ticks and {res.measurements} measurements with {what}")
        print(f"largest setpoint difference (q, thrust): {res.max_setpoint_diff:.3g}"
              + (f"; {res.setpoints_missing} ticks where only one side sent a setpoint"
                 if res.setpoints_missing else ""))
        if res.redetect_mode:
            print(f"re-detected {res.redetected} camera measurements ({res.redetect_mode}"
                  + (f"; {res.redetect_missing} frames not in the log" if res.redetect_missing
                     else "")
                  + (f"; {res.redetect_lossy} from JPEG, so not exact: log.camera_format = "
                     "\"png\" keeps them lossless" if res.redetect_lossy else "") + ")")
        if "figure" in out:
            print(out["figure"])
    return 0
