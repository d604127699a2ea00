#!/usr/bin/env python3
"""The control loop's period with the live view on (a Foxglove client watching) against off.

Flies ``aaal dry-run`` (the whole flight: stub world, carrier, the app over MAVSDK and Zenoh)
in pairs, the live view off in one and on in the other (``log.live.enabled``, issue 20 item 6),
the order alternating from pair to pair so that a drift of the machine's load falls on both.
With the view on, a WebSocket client in this process subscribes to every channel the app
advertises and counts what it receives, as Foxglove would. Each dry run reports its own
``loop_period_p99_ms`` (the 100 Hz loop's period, measured by the app); the figure is the ratio
of the medians, on against off, in one run of this script.

    .venv/bin/python bench/live_view.py [--pairs 2] [--source mocap|camera] [--json]

``--json`` prints ``{"period_p99_ms_live_off", "period_p99_ms_live_on", "ratio_on_off",
"landed_off", "landed_on", "live_messages", "runs"}``. Needs the ``live`` extra (foxglove-sdk)
and ``websockets`` (both in ``.[test]``).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import statistics
import sys
import tempfile
from pathlib import Path

from mocap.base.ports import free_tcp_port

ROOT = Path(__file__).resolve().parents[1]


async def _watch(port: int, counts: dict[str, int]) -> None:
    """Subscribe to every channel the server at ``port`` advertises; count messages per topic."""
    import websockets  # the test extra; only needed with the view on

    url = f"ws://127.0.0.1:{port}"
    while True:  # the server starts with the app, after the stub world and bring-up
        try:
            ws = await websockets.connect(url, subprotocols=["foxglove.sdk.v1"])
            break
        except OSError:
            await asyncio.sleep(0.1)
    topics: dict[int, str] = {}
    async with ws:
        with contextlib.suppress(websockets.ConnectionClosed):
            async for frame in ws:
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") != "advertise":
                        continue
                    subs = []
                    for ch in msg["channels"]:
                        sid = len(topics) + 1
                        topics[sid] = ch["topic"]
                        subs.append({"id": sid, "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                elif frame[0] == 0x01:  # message data: subscription id, log time, payload
                    sid = int.from_bytes(frame[1:5], "little")
                    counts[topics.get(sid, "?")] = counts.get(topics.get(sid, "?"), 0) + 1


async def fly(source: str, live: bool, log_dir: str) -> dict:
    """One dry run; with ``live`` the view is served and watched. Its result and what came."""
    cmd = [sys.executable, "-m", "aaal_flight", "dry-run", "--json", "--no-report",
           "--source", source, "--log-dir", log_dir]
    counts: dict[str, int] = {}
    watcher = None
    if live:
        port = free_tcp_port()
        cmd += ["--set", "log.live.enabled=true", "--set", f"log.live.port={port}"]
        watcher = asyncio.create_task(_watch(port, counts))
    proc = await asyncio.create_subprocess_exec(*cmd, cwd=ROOT, stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.DEVNULL)
    out, _ = await proc.communicate()
    if watcher is not None:
        watcher.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await watcher
    try:
        res = json.loads(out.decode().strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        res = {"landed": False, "reason": f"no result (exit {proc.returncode})"}
    return {"live": live, "landed": bool(res.get("landed")), "reason": res.get("reason"),
            "loop_period_p99_ms": res.get("loop_period_p99_ms"),
            "live_messages": sum(counts.values()), "live_topics": len(counts)}


def _median(runs: list[dict]) -> float | None:
    xs = [r["loop_period_p99_ms"] for r in runs if r["loop_period_p99_ms"] is not None]
    return statistics.median(xs) if xs else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=2,
                    help="pairs of dry runs, live view off and on (default 2)")
    ap.add_argument("--source", choices=("mocap", "camera"), default="mocap",
                    help="the dry run's pose source (default mocap; camera adds its frames)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    runs: list[dict] = []
    with tempfile.TemporaryDirectory() as d:
        for k in range(args.pairs):
            for live in ((False, True) if k % 2 == 0 else (True, False)):
                r = asyncio.run(fly(args.source, live, f"{d}/{k}-{int(live)}"))
                runs.append(r)
                if not args.json:
                    print(f"pair {k + 1}, live {'on ' if live else 'off'}: "
                          f"p99 {r['loop_period_p99_ms']} ms, landed {r['landed']}, "
                          f"{r['live_messages']} live messages on {r['live_topics']} topics",
                          file=sys.stderr, flush=True)
    off = [r for r in runs if not r["live"]]
    on = [r for r in runs if r["live"]]
    p_off, p_on = _median(off), _median(on)
    out = {"period_p99_ms_live_off": p_off, "period_p99_ms_live_on": p_on,
           "ratio_on_off": None if not (p_off and p_on) else round(p_on / p_off, 3),
           "landed_off": sum(r["landed"] for r in off), "landed_on": sum(r["landed"] for r in on),
           "live_messages": sum(r["live_messages"] for r in on), "source": args.source,
           "runs": runs}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"100 Hz loop period p99 (median of {args.pairs} each): live view off {p_off} ms, "
              f"on {p_on} ms (ratio {out['ratio_on_off']}); landed {out['landed_off']}/"
              f"{len(off)} off, {out['landed_on']}/{len(on)} on; {out['live_messages']} "
              f"messages received live")
    return 0 if out["landed_off"] == len(off) and out["landed_on"] == len(on) else 1


if __name__ == "__main__":
    raise SystemExit(main())
