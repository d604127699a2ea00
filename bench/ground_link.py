#!/usr/bin/env python3
"""Does the ground link delay a 100 Hz control loop when the broker dies, hangs or restarts?

Runs a 100 Hz asyncio loop (absolute deadlines, like the flight app's) that calls
``publish_telemetry`` every step and ``publish_event`` every 10th, through phases:

  baseline   no link task at all (the loop's own jitter on this machine)
  up         link connected to a real mosquitto
  killed     broker SIGKILLed (connection reset; reconnect attempts fail)
  restarted  broker started again on the same port; link reconnects with backoff
  frozen     broker SIGSTOPped (TCP open, nothing answers: the slow/hung broker)
  thawed     SIGCONT

and prints, per phase, the loop period statistics, the worst lateness against the deadline,
the longest ``publish_*`` call, and the telemetry an operator client received.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import os
import shutil
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import aiomqtt  # noqa: E402

from aaal_flight.ground.config import GroundLinkConfig  # noqa: E402
from aaal_flight.ground.link import GroundLink  # noqa: E402
from aaal_flight.ground.mosquitto import (  # noqa: E402
    broker_conf_text,
    local_broker_user,
    start_broker,
    stop_broker,
)
from mocap.base.ports import free_tcp_port  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PHASES = ("baseline", "up", "killed", "restarted", "frozen", "thawed")
DT_S = 0.01


def _pct(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100 * (len(xs) - 1))))] if xs else float("nan")


async def _operator(port: int, counts: dict[str, int], phase: list[str]) -> None:
    """Counts telemetry by phase; reconnects on its own when the broker comes back."""
    while True:
        try:
            async with aiomqtt.Client("127.0.0.1", port, username="operator",
                                      password="aaal-test-operator", timeout=1.0) as c:
                await c.subscribe("aaal/bench/telemetry")
                async for _ in c.messages:
                    counts[phase[0]] = counts.get(phase[0], 0) + 1
        except aiomqtt.MqttError:
            await asyncio.sleep(0.1)


async def bench(phase_s: float, work_dir: Path) -> dict:
    shutil.copy(REPO / "config/mosquitto/test.passwd", work_dir / "passwd")
    shutil.copy(REPO / "config/mosquitto/test.acl", work_dir / "acl")
    (work_dir / "vehicle.pw").write_text("aaal-test-vehicle\n")
    port = free_tcp_port()
    conf = work_dir / "mosquitto.conf"
    conf.write_text(broker_conf_text(port=port, password_file=str(work_dir / "passwd"),
                                     acl_file=str(work_dir / "acl"),
                                     run_as_user=local_broker_user()))
    log = work_dir / "broker.log"
    proc = start_broker(conf, port=port, log_path=log)
    cfg = GroundLinkConfig(port=port, vehicle_id="bench", password_file=str(work_dir /
                                                                            "vehicle.pw"),
                           reconnect_min_s=0.1, reconnect_max_s=1.0, publish_timeout_s=1.0,
                           keepalive_s=2)
    link = GroundLink(cfg)
    loop = asyncio.get_running_loop()
    phase = ["baseline"]
    received: dict[str, int] = {}
    op_task = asyncio.create_task(_operator(port, received, phase))
    link_task: asyncio.Task[None] | None = None
    per: dict[str, dict[str, list[float]]] = {p: {"period": [], "late": [], "call": []}
                                              for p in PHASES}
    restart_t: float | None = None
    reconnect_s: float | None = None
    try:
        t0 = loop.time()
        deadline = t0
        last_wake = None
        step = 0
        for name in PHASES:
            phase[0] = name
            if name == "up":
                link_task = asyncio.create_task(link.run())
            elif name == "killed":
                stop_broker(proc, kill=True)
            elif name == "restarted":
                proc = start_broker(conf, port=port, log_path=log)
                restart_t = loop.time()
            elif name == "frozen":
                os.kill(proc.pid, signal.SIGSTOP)
            elif name == "thawed":
                os.kill(proc.pid, signal.SIGCONT)
            end = loop.time() + phase_s
            last_wake = None  # the phase switch itself (a broker start) is not a loop step
            deadline = loop.time()
            while loop.time() < end:
                deadline += DT_S
                await asyncio.sleep(max(0.0, deadline - loop.time()))
                now = loop.time()
                step += 1
                if last_wake is not None:
                    per[name]["period"].append(now - last_wake)
                per[name]["late"].append(now - deadline)
                last_wake = now
                if name != "baseline":
                    c0 = time.perf_counter()
                    link.publish_telemetry({"q": 1, "step": step, "e_p_m": [0.1, 0.2, 0.3]},
                                           t_s=now - t0)
                    if step % 10 == 0:
                        link.publish_event("tick", f"step {step}", t_s=now - t0)
                    per[name]["call"].append(time.perf_counter() - c0)
                if (reconnect_s is None and restart_t is not None and link.connected):
                    reconnect_s = now - restart_t
        # give the operator the last messages
        await asyncio.sleep(0.3)
    finally:
        for task in (link_task, op_task):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGCONT)
        stop_broker(proc)
    phases = {}
    for name in PHASES:
        d = per[name]
        periods_ms = [1e3 * x for x in d["period"]]
        phases[name] = {
            "steps": len(d["late"]),
            "period_mean_ms": statistics.fmean(periods_ms) if periods_ms else None,
            "period_p50_ms": _pct(periods_ms, 50),
            "period_p99_ms": _pct(periods_ms, 99),
            "period_max_ms": max(periods_ms) if periods_ms else None,
            "late_max_ms": 1e3 * max(d["late"]) if d["late"] else None,
            "publish_call_max_us": 1e6 * max(d["call"]) if d["call"] else None,
            "telemetry_received": received.get(name, 0),
        }
    return {"loop_hz": 1 / DT_S, "phase_s": phase_s, "phases": phases,
            "reconnect_after_restart_s": reconnect_s,
            "link": {k: v for k, v in vars(link.stats).items()}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--phase-s", type=float, default=1.5, help="seconds per phase")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--verbose", action="store_true", help="show the link's log lines")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.ERROR)
    with tempfile.TemporaryDirectory() as d:
        res = asyncio.run(bench(args.phase_s, Path(d)))
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"100 Hz loop, {args.phase_s:g} s per phase (period target 10.00 ms)")
    print(f"{'phase':<10} {'steps':>5} {'mean':>7} {'p50':>7} {'p99':>7} {'max':>7} "
          f"{'late max':>9} {'call max':>9} {'tel rx':>6}")
    for name, f in res["phases"].items():
        call = "-" if f["publish_call_max_us"] is None else f"{f['publish_call_max_us']:.0f}us"
        print(f"{name:<10} {f['steps']:>5} {f['period_mean_ms']:>6.2f}m "
              f"{f['period_p50_ms']:>6.2f}m {f['period_p99_ms']:>6.2f}m "
              f"{f['period_max_ms']:>6.2f}m {f['late_max_ms']:>8.2f}m {call:>9} "
              f"{f['telemetry_received']:>6}")
    r = res["reconnect_after_restart_s"]
    print(f"reconnected {r:.2f} s after the broker restart" if r is not None
          else "did not reconnect within the phase")
    s = res["link"]
    print(f"link: connects={s['connects']} failures={s['connect_failures']} "
          f"telemetry sent={s['telemetry_sent']} dropped={s['telemetry_dropped']} "
          f"events sent={s['events_sent']} dropped={s['events_dropped']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
