"""Mocap latency over real Zenoh on loopback: two bodies at 240 Hz, publisher in another process.

Two paths, measured in the same run (``--path both``, the default):

* ``direct``: the subscriber (this process) listens on ``tcp/127.0.0.1:PORT``; a child process
  connects, waits until its publishers match the subscriber, then publishes ``--seconds`` of
  poses for two bodies at ``--rate-hz``. Latency is ``t_receive - t_capture`` on
  ``CLOCK_MONOTONIC``, which both processes share. Loss is the samples published but never
  accepted.
* ``natnet``: the NatNet server simulator of the tests (a child process) streams NatNet 4.1
  frames over UDP loopback to the real bridge process (``python -m mocap.bridges.natnet``,
  unicast: NAT_CONNECT, keep-alive, model definitions), which publishes on Zenoh to the
  subscriber here. Latency is end to end, from the frame's send time to the subscriber's
  receive time (each frame carries its number in Motive's up axis); ``bridge_p99_ms`` is the
  part after the bridge's receive stamp. The first 0.5 s (connect, names, Zenoh routes) is not
  counted; every frame sent after it is, so loss includes UDP and the bridge.

    .venv/bin/python bench/mocap_latency.py            # human-readable figures
    .venv/bin/python bench/mocap_latency.py --json     # {"direct": {...}, "natnet": {...}}
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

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


def natnet_sim(rate_hz: float, seconds: float, warmup_s: float) -> int:
    """Child process: the NatNet simulator. Prints its port, streams once a client has its
    names, and at the end prints the send times of the measured window as JSON."""
    from tests.mocap.bridges.natnet_sim import NatNetServerSim

    sim = NatNetServerSim(version=(4, 1, 0, 0), bodies={1: BODIES[0], 2: BODIES[1]},
                          rate_hz=rate_hz, client_timeout_s=5.0)
    sim.send_times, sim.motive_latency_ticks = {}, 0
    with sim:
        print(sim.port, flush=True)
        deadline = time.monotonic() + 20.0
        while sim.modeldef_requests == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(warmup_s)  # names, publishers and Zenoh routes settle
        first = sim.frame_number + 1
        time.sleep(seconds)
        last = sim.frame_number
        sim.client = None  # stop streaming: the bridge leaves after its idle timeout
    window = {k: t for k, t in sim.send_times.items() if first <= k <= last}
    print(json.dumps({"send_times": window}), flush=True)
    return 0


def run_natnet(rate_hz: float, seconds: float, warmup_s: float = 0.5) -> dict:
    """The NatNet path: simulator process → UDP → bridge process → Zenoh → subscriber here."""
    port = free_tcp_port()
    session = open_session(loopback_config(listen_port=port))
    rx: list[tuple[int, str, float, float]] = []  # frame, body, t_receive, t_capture
    lock = threading.Lock()

    def on_accept(msg) -> None:
        with lock:
            rx.append((int(round(msg.p_enu_m[2])), msg.body, msg.t_receive_s, msg.t_capture_s))

    sub = PoseSubscriber(session, on_accept=on_accept)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # this checkout's bridge and simulator
    sim = subprocess.Popen([sys.executable, __file__, "--role", "natnet-sim", "--rate-hz",
                            str(rate_hz), "--seconds", str(seconds), "--warmup-s", str(warmup_s)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    sim_port = int(sim.stdout.readline())
    bridge = subprocess.Popen(
        [sys.executable, "-m", "mocap.bridges.natnet", "--quiet", "--json",
         "--idle-timeout-s", "1.0", "--set", 'natnet.server_address="127.0.0.1"',
         "--set", 'natnet.multicast_group=""', "--set", f"natnet.command_port={sim_port}",
         "--set", 'natnet.bind_address="127.0.0.1"', "--set", "zenoh.multicast_scouting=false",
         "--set", f'zenoh.connect=["tcp/127.0.0.1:{port}"]'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    sim_out, sim_err = sim.communicate(timeout=seconds + warmup_s + 60)
    out, err = bridge.communicate(timeout=30)
    time.sleep(0.1)
    sub.close()
    session.close()
    if sim.returncode != 0 or not sim_out.strip():
        raise SystemExit(f"natnet simulator failed: {sim_err[-500:]}")
    sent = {int(k): t for k, t in json.loads(sim_out.strip().splitlines()[-1])
            ["send_times"].items()}
    with lock:
        got = [(k, b, t_rx, t_cap) for k, b, t_rx, t_cap in rx if k in sent]
    if not got:
        raise SystemExit(f"natnet bridge: nothing arrived: {err[-500:]}")
    e2e = np.array([t_rx - sent[k] for k, _, t_rx, _ in got]) * 1e3
    after_bridge = np.array([t_rx - t_cap for _, _, t_rx, t_cap in got]) * 1e3
    figures = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    return {
        "p50_ms": float(np.percentile(e2e, 50)), "p99_ms": float(np.percentile(e2e, 99)),
        "max_ms": float(e2e.max()), "bridge_p99_ms": float(np.percentile(after_bridge, 99)),
        "lost": len(sent) * len(BODIES) - len({(k, b) for k, b, _, _ in got}),
        "received": len(got), "sent": len(sent) * len(BODIES),
        "rate_hz": rate_hz, "bodies": len(BODIES), "seconds": seconds,
        "bridge_counters": figures.get("counters", {}),
    }


def _print(name: str, r: dict) -> None:
    print(f"  {name:<7} p50 {r['p50_ms']:.3f} ms   p99 {r['p99_ms']:.3f} ms   max "
          f"{r['max_ms']:.3f} ms   sent {r['sent']}   received {r['received']}   lost {r['lost']}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate-hz", type=float, default=240.0)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--path", choices=["both", "direct", "natnet"], default="both",
                    help="direct publisher, NatNet simulator → bridge, or both (default)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    ap.add_argument("--role", choices=["sub", "pub", "natnet-sim"], default="sub",
                    help=argparse.SUPPRESS)
    ap.add_argument("--warmup-s", type=float, default=0.5, help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.role == "pub":
        return publish(a.port, a.rate_hz, a.seconds)
    if a.role == "natnet-sim":
        return natnet_sim(a.rate_hz, a.seconds, a.warmup_s)
    res = {}
    if a.path in ("both", "direct"):
        res["direct"] = run(a.rate_hz, a.seconds)
    if a.path in ("both", "natnet"):
        res["natnet"] = run_natnet(a.rate_hz, a.seconds)
    if "direct" in res and "natnet" in res and res["direct"]["p99_ms"] > 0:
        res["natnet_p99_over_direct"] = res["natnet"]["p99_ms"] / res["direct"]["p99_ms"]
    if a.json:
        print(json.dumps(res))
        return 0
    print(f"mocap latency, {len(BODIES)} bodies at {a.rate_hz:g} Hz for {a.seconds:g} s over "
          "Zenoh tcp loopback, publisher in another process")
    for name, r in res.items():
        if isinstance(r, dict):
            _print(name, r)
    if "natnet" in res:
        r = res["natnet"]
        print(f"  natnet: end to end from the simulator's send (UDP + bridge + Zenoh); after "
              f"the bridge's stamp p99 {r['bridge_p99_ms']:.3f} ms; bridge counters "
              f"{r['bridge_counters']}")
    if "natnet_p99_over_direct" in res:
        print(f"  natnet p99 / direct p99 = {res['natnet_p99_over_direct']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
