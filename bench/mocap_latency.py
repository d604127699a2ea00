"""Mocap latency over real Zenoh on loopback: two bodies at 240 Hz, publisher in another process.

The subscriber (this process) listens on ``tcp/127.0.0.1:PORT``; a child process connects,
waits until its publishers match the subscriber, then publishes ``--seconds`` of poses for two
bodies at ``--rate-hz``. Latency is ``t_receive - t_capture`` on ``CLOCK_MONOTONIC``, which both
processes share. Loss is the samples published but never accepted.

    .venv/bin/python bench/mocap_latency.py            # human-readable figures
    .venv/bin/python bench/mocap_latency.py --json     # {"p50_ms", "p99_ms", "lost", ...}
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from mocap.base.ports import free_tcp_port  # noqa: E402
from mocap.streams.zenoh_io import PosePublisher, PoseSubscriber, loopback_config, open_session  # noqa: E402

BODIES = ("follower", "carrier")


def publish(port: int, rate_hz: float, seconds: float) -> int:
    """Child process: publish both bodies on a fixed schedule; print the count sent."""
    session = open_session(loopback_config(connect_ports=[port]))
    pubs = [PosePublisher(session, b) for b in BODIES]
    deadline = time.monotonic() + 10.0
    while not all(p.matched for p in pubs):
        if time.monotonic() > deadline:
            raise SystemExit("publisher: no subscriber matched within 10 s")
        time.sleep(0.005)
    time.sleep(0.1)  # matching is declared before routes settle; do not count that as loss
    n = int(round(rate_hz * seconds))
    period = 1.0 / rate_hz
    t0 = time.monotonic()
    for i in range(n):
        t_next = t0 + i * period
        while (now := time.monotonic()) < t_next:
            time.sleep(min(0.0005, t_next - now))
        for k, p in enumerate(pubs):
            a = 0.5 * i * period
            p.publish(time.monotonic(), (math.cos(a) + k, math.sin(a), 1.0),
                      (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)))
    time.sleep(0.2)
    session.close()
    print(n, flush=True)
    return 0


def run(rate_hz: float, seconds: float) -> dict:
    port = free_tcp_port()
    session = open_session(loopback_config(listen_port=port))
    lat: list[float] = []
    lock = threading.Lock()

    def on_accept(msg) -> None:
        with lock:
            lat.append(msg.t_receive_s - msg.t_capture_s)

    sub = PoseSubscriber(session, on_accept=on_accept)
    child = subprocess.run(
        [sys.executable, __file__, "--role", "pub", "--port", str(port),
         "--rate-hz", str(rate_hz), "--seconds", str(seconds)],
        capture_output=True, text=True, timeout=seconds + 30)
    if child.returncode != 0:
        raise SystemExit(f"publisher failed: {child.stderr.strip()}")
    sent_per_body = int(child.stdout.split()[-1])
    time.sleep(0.1)
    counters = {b: sub.body_counters(b) for b in BODIES}
    sub.close()
    session.close()
    with lock:
        ms = np.array(lat) * 1e3
    lost = sum(sent_per_body - counters[b].accepted for b in BODIES)
    return {
        "p50_ms": float(np.percentile(ms, 50)) if ms.size else math.nan,
        "p99_ms": float(np.percentile(ms, 99)) if ms.size else math.nan,
        "max_ms": float(ms.max()) if ms.size else math.nan,
        "lost": int(lost),
        "received": int(ms.size),
        "sent": sent_per_body * len(BODIES),
        "rate_hz": rate_hz, "bodies": len(BODIES), "seconds": seconds,
        "out_of_order": sum(c.out_of_order for c in counters.values()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate-hz", type=float, default=240.0)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    ap.add_argument("--role", choices=["sub", "pub"], default="sub", help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.role == "pub":
        return publish(a.port, a.rate_hz, a.seconds)
    r = run(a.rate_hz, a.seconds)
    if a.json:
        print(json.dumps(r))
    else:
        print(f"mocap latency, {r['bodies']} bodies at {r['rate_hz']:g} Hz for {r['seconds']:g} s "
              f"over Zenoh tcp loopback, publisher in another process")
        print(f"  p50 {r['p50_ms']:.3f} ms   p99 {r['p99_ms']:.3f} ms   max {r['max_ms']:.3f} ms")
        print(f"  sent {r['sent']}   received {r['received']}   lost {r['lost']}   "
              f"out of order {r['out_of_order']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
