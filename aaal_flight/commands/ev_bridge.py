"""``aaal ev-bridge CONFIG``: mocap → PX4 external vision, as its own long-running process."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
import sys
import time

from aaal_flight.resources import arg_type


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "ev-bridge", help="feed PX4 the mocap (external vision) and route its link, "
        "independently of the flight app",
        description="Owns PX4's MAVLink link ([external_vision.bridge] px4_url), forwards the "
        "follower's mocap pose ([external_vision] body) as ODOMETRY EKF2 fuses, sets the global "
        "origin once PX4 has a local position, and routes the flight app and QGC through itself "
        "(forward_urls). Runs until Ctrl-C/SIGTERM (or --duration); keep it running while the "
        "app starts, lands, exits or crashes (docs/arena.md). With [log.live] enabled it serves "
        "its status and the poses it forwards to Foxglove (docs/flight-log.md).")
    p.add_argument("config", type=arg_type("config"),
                   help="flight configuration (the same file the app flies with)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. "
                        "--set external_vision.bridge.px4_url=udpin://127.0.0.1:14550")
    p.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (0: never)")
    p.add_argument("--json", action="store_true",
                   help="one JSON status line per second and a final one")
    p.set_defaults(func=run)


def _start_live(cfg):
    """The live Foxglove view ([log.live] of the same config), or None (off, or it failed:
    said on stderr; the bridge runs on without it)."""
    if not cfg.log.live.enabled:
        return None
    from aaal_flight.log.live import LiveView
    from aaal_flight.resources import MissingExtra
    try:
        live = LiveView(cfg.log.live, name="aaal ev-bridge")
    except (MissingExtra, RuntimeError, OSError) as exc:
        print(f"aaal ev-bridge: live view not started: {exc}", file=sys.stderr)
        return None
    print(f"ev-bridge: live view on ws://{cfg.log.live.host}:{live.port}", file=sys.stderr,
          flush=True)
    return live


def run(args: argparse.Namespace) -> int:
    from aaal_flight.edges.ev_bridge import EvBridgeError, run_bridge
    from aaal_flight.follower.config import load_flight_config
    cfg = load_flight_config(args.config, args.overrides)
    if not cfg.external_vision.enabled:
        print(f"aaal ev-bridge: {args.config}: [external_vision] enabled = false: PX4 does not "
              "take its position from the mocap in this configuration", file=sys.stderr)
        return 2

    live = _start_live(cfg)

    def show(st) -> None:
        if live is not None:  # the operator's Foxglove sees the bridge's status live
            live.publish_json("/ev_bridge/status", "aaal.Record",
                              {**st.as_dict(), "live_errors": live.errors},
                              time.monotonic_ns())
        if args.json:
            print(json.dumps({"status": st.as_dict()}), flush=True)
        else:
            c = st.counters
            print(f"ev-bridge: {st.rate_hz:4.0f} Hz to PX4 (system {st.px4_system_id}), PX4 "
                  f"position {'yes' if st.px4_position else 'NO'}, origin "
                  f"{'set' if st.origin_set else 'not set'}; stale {c.get('stale', 0)}, "
                  f"no data {c.get('no_data', 0)}, errors {c.get('errors', 0)}", flush=True)

    async def main():
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, stop.set)
        # the poses it forwards, served live on the app's channels (LiveView.publish_mocap)
        return await run_bridge(cfg, duration_s=args.duration or None, stop=stop, on_status=show,
                                on_forward=live.publish_mocap if live is not None else None)
    try:
        final = asyncio.run(main())
    except EvBridgeError as exc:
        print(f"aaal ev-bridge: {exc}", file=sys.stderr)
        return 1
    finally:
        if live is not None:
            live.close()
    if args.json:
        print(json.dumps({"final": final.as_dict()}), flush=True)
    return 0
