"""``aaal mocap-bridge {natnet,ros2,vicon} CONFIG``: run one mocap bridge onto the pose keys.

Every bridge publishes poses on ``<prefix>/<body>/pose`` and its status on
``<prefix>/_bridges/<name>/status`` (see ``aaal mocap-status``); docs/mocap.md.
"""

from __future__ import annotations

import argparse
import json
import sys

from mocap.base.tomlconf import load


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "mocap-bridge", help="run a mocap bridge (OptiTrack NatNet, ROS 2, Vicon) onto Zenoh",
        description="Bridge a motion-capture system onto the app's pose keys. Each bridge "
                    "prints its status line every status_period_s on stderr and publishes it "
                    "on Zenoh, where aaal mocap-status shows it.")
    sub = p.add_subparsers(dest="bridge", metavar="BRIDGE", required=True)
    from mocap.bridges.natnet import add_arguments
    n = sub.add_parser("natnet", help="OptiTrack Motive (NatNet 3.0-4.x)",
                       description="NatNet 3.0-4.x: unicast (NAT_CONNECT, keep-alive), "
                                   "multicast, or passive multicast with --natnet-version.")
    n.add_argument("config", metavar="CONFIG", help="TOML with [natnet] and [zenoh]")
    add_arguments(n)
    r = sub.add_parser("ros2", help="geometry_msgs/PoseStamped topics (via zenoh-bridge-ros2dds)",
                       description="Relay ROS 2 PoseStamped topics (vrpn_mocap, mocap4r2 through "
                                   "zenoh-bridge-ros2dds or rmw_zenoh) onto the pose keys.")
    v = sub.add_parser("vicon", help="Vicon DataStream (the 'vicon' extra)",
                       description="Vicon DataStream SDK (pyvicon-datastream) onto the pose keys.")
    for q in (r, v):
        q.add_argument("config", metavar="CONFIG", help="TOML bridge config")
        q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a config value, e.g. zenoh.mode=client")
        q.add_argument("--seconds", type=float, default=None, help="stop after this long")
        q.add_argument("--quiet", action="store_true", help="no status line while running")
        q.add_argument("--json", action="store_true", help="print the final counts as JSON")
    p.set_defaults(func=run)


def _printer(args: argparse.Namespace):
    from mocap.bridges.status import print_status
    return None if args.quiet or args.json else print_status


def run(args: argparse.Namespace) -> int:
    if args.bridge == "natnet":
        from mocap.bridges.natnet import run_from_args
        return run_from_args(args.config, args)
    if args.bridge == "ros2":
        from mocap.bridges.ros2 import Ros2BridgeConfig, run_ros2_bridge
        cfg = load(Ros2BridgeConfig, args.config, args.set)
        figures = run_ros2_bridge(cfg, seconds=args.seconds, on_status=_printer(args))
    else:
        from mocap.bridges.vicon import ViconBridgeConfig, run_vicon_bridge
        cfg = load(ViconBridgeConfig, args.config, args.set)
        try:
            figures = run_vicon_bridge(cfg, seconds=args.seconds, on_status=_printer(args))
        except ImportError as exc:
            print(f"aaal mocap-bridge vicon: {exc}", file=sys.stderr)
            return 2
    print(json.dumps(figures) if args.json else
          " ".join(f"{k} {v}" for k, v in figures.items() if not isinstance(v, dict)))
    return 0
