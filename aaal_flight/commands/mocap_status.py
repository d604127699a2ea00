"""``aaal mocap-status``: every mocap bridge's status, live, one line per body.

Listens on Zenoh for ``<prefix>/_bridges/*/status`` (published by every bridge about once a
second) and prints, every ``--every-s``, a head line per bridge (state, refusals by reason)
and one line per body (rate, age, published / occluded / dropped / rejected counts,
publisher id). A bridge not heard for ``--stale-s`` is shown as SILENT. With ``--ground
CONFIG`` every status is also published on the ground link (``<prefix>/<vehicle>/mocap``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import threading
import time
from dataclasses import dataclass, field

from mocap.streams.zenoh_io import ZenohConfig


@dataclass(frozen=True)
class StatusViewConfig:
    """The ``[zenoh]`` session of ``aaal mocap-status`` (a bridge's config file does)."""

    zenoh: ZenohConfig = field(default_factory=ZenohConfig)


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "mocap-status", help="live status of every mocap bridge, one line per body",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None)
    p.add_argument("--config", help="TOML with a [zenoh] table (a bridge's config file does; "
                                    "other tables are ignored)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a [zenoh] value, e.g. zenoh.connect=[\"tcp/10.0.0.2:7447\"]")
    p.add_argument("--every-s", type=float, default=1.0, help="print this often")
    p.add_argument("--stale-s", type=float, default=3.0,
                   help="a bridge not heard for this long is shown SILENT")
    p.add_argument("--seconds", type=float, default=None, help="stop after this long")
    p.add_argument("--once", action="store_true",
                   help="print the first status of each bridge heard within --seconds "
                        "(default 5), then exit; exit 1 if none")
    p.add_argument("--ground", metavar="CONFIG",
                   help="also publish every status on the ground link ([ground] of CONFIG)")
    p.add_argument("--json", action="store_true", help="one JSON object per status received")
    p.set_defaults(func=run)


def _zenoh_config(args: argparse.Namespace) -> ZenohConfig:
    from mocap.base.tomlconf import apply_overrides, build, read_toml
    table = read_toml(args.config) if args.config else {}
    table = apply_overrides({"zenoh": dict(table.get("zenoh", {}))}, args.set)
    return build(StatusViewConfig, table, source=args.config or "<defaults>").zenoh


def run(args: argparse.Namespace) -> int:
    from mocap.bridges.status import all_status_key, decode, format_lines, to_dict
    from mocap.streams.zenoh_io import open_session

    zcfg = _zenoh_config(args)
    uplink = None
    if args.ground:
        from aaal_flight.ground.config import GroundLinkConfig
        from aaal_flight.ground.mocap_uplink import MocapUplink
        from mocap.base.tomlconf import build, read_toml
        raw = read_toml(args.ground)
        uplink = MocapUplink(build(GroundLinkConfig, dict(raw.get("ground", raw)),
                                   source=args.ground))
    latest: dict[str, tuple[float, object]] = {}
    lock = threading.Lock()
    bad = [0]

    def on_status(sample) -> None:  # Zenoh thread
        try:
            st = decode(sample.payload.to_bytes())
        except ValueError:
            with lock:
                bad[0] += 1
            return
        with lock:
            latest[st.bridge] = (time.monotonic(), st)
        if args.json:
            print(json.dumps(to_dict(st)), flush=True)
        if uplink is not None:
            uplink.offer(to_dict(st))

    session = open_session(zcfg)
    sub = session.declare_subscriber(all_status_key(zcfg.keys), on_status)
    seconds = args.seconds if args.seconds is not None else (5.0 if args.once else None)
    stop = threading.Event()
    ground_thread = None
    if uplink is not None:
        ground_thread = threading.Thread(target=_run_uplink, args=(uplink, stop), daemon=True)
        ground_thread.start()
    t_end = None if seconds is None else time.monotonic() + seconds
    try:
        while t_end is None or time.monotonic() < t_end:
            time.sleep(min(args.every_s, 0.05) if args.once else args.every_s)
            with lock:
                snap = dict(latest)
            if args.once and snap:
                time.sleep(0.2)  # let the other bridges' statuses of this second arrive
                with lock:
                    snap = dict(latest)
                break
            if not args.json:
                _print(snap, args.stale_s, bad[0], format_lines)
    except KeyboardInterrupt:
        pass
    finally:
        if uplink is not None:
            time.sleep(0.3)  # let the last statuses leave
        stop.set()
        sub.undeclare()
        session.close()
        if ground_thread is not None:
            ground_thread.join(timeout=2)
    if args.once:
        if not snap:
            print("no mocap bridge status heard", file=sys.stderr)
            return 1
        if not args.json:
            _print(snap, args.stale_s, bad[0], format_lines)
    return 0


def _print(snap, stale_s: float, bad: int, format_lines) -> None:
    now = time.monotonic()
    lines = []
    for name in sorted(snap):
        t_heard, st = snap[name]
        head, *rest = format_lines(st)
        if now - t_heard > stale_s:
            head += f"   SILENT for {now - t_heard:.1f} s"
        lines += [head, *rest]
    if bad:
        lines.append(f"({bad} undecodable status payloads)")
    print("\n".join(lines) if lines else "no mocap bridge heard yet", flush=True)


def _run_uplink(uplink, stop: threading.Event) -> None:
    async def main() -> None:
        task = asyncio.create_task(uplink.run())
        while not stop.is_set() and not task.done():
            await asyncio.sleep(0.05)
        task.cancel()
        try:
            await task
        except (asyncio.CancelledError, Exception) as exc:  # refused for good: say so
            if not isinstance(exc, asyncio.CancelledError):
                print(f"aaal mocap-status: ground link: {exc}", file=sys.stderr)

    asyncio.run(main())
