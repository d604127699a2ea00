#!/usr/bin/env python3
"""End-to-end latency of the flight path and the control loop's period jitter.

A pose published on Zenoh (carrier body, by a separate publisher process, capture time on the
machine's monotonic clock) → the app's MocapSource → estimator + controller + supervisor →
``VehicleLink.send_attitude`` (MAVSDK mavlink_direct, UDP) → SET_ATTITUDE_TARGET received by the
stub vehicle. The stub runs in a thread of this process so its receive times share the clock;
the app's control loop runs in the main thread's event loop, as in ``aaal fly``.

For every setpoint: e2e = stub receive time − capture time of the newest pose the tick used
(this includes the wait for the next tick: at 100 Hz up to 10 ms). Jitter = |period − 1/rate|.

    .venv/bin/python bench/latency.py [--seconds 10] [--json]

``--json`` prints ``{"e2e_p50_ms", "e2e_p99_ms", "jitter_p99_ms_100hz", "jitter_p99_ms_250hz",
...}``. Target: e2e p99 ≤ 10 ms, jitter p99 ≤ 2 ms at 100 Hz.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import subprocess
import sys
import textwrap
import time

import numpy as np

from aaal_flight.core.config import CompensatorConfig, ControllerConfig, EstimatorConfig
from aaal_flight.core.controller import Controller
from aaal_flight.edges.pose_sources import MocapSource, MocapSourceConfig
from aaal_flight.edges.state_history import StateHistory
from aaal_flight.edges.vehicle_link import VehicleLink, VehicleLinkConfig
from mocap.base.ports import free_tcp_port
from mocap.streams.zenoh_io import loopback_config
from safety.config import SafetyConfig
from safety.messages import SupervisorInput
from safety.supervisor import Supervisor
from sim_stub.stub_thread import StubThread

PUBLISHER = textwrap.dedent("""
    import math, sys, time
    from mocap.streams.zenoh_io import PosePublisher, loopback_config, open_session
    s = open_session(loopback_config(listen_port=int(sys.argv[1])))
    pub = PosePublisher(s, "pad")
    rate, t_end = float(sys.argv[2]), time.monotonic() + float(sys.argv[3])
    print("ready", flush=True)
    k, t0 = 0, time.monotonic()
    while time.monotonic() < t_end:
        t = time.monotonic()
        a = 0.6 * (t - t0)
        pub.publish(t, (math.cos(a), math.sin(a), 1.1), (1.0, 0.0, 0.0, 0.0))
        k += 1
        time.sleep(max(0.0, t0 + k / rate - time.monotonic()))
    s.close()
""")


async def measure(rate_hz: float, seconds: float, pose_rate_hz: float) -> dict:
    stub = StubThread()
    stub.start()
    vehicle = stub.world.vehicles[0]
    zport = free_tcp_port()
    pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(zport), str(pose_rate_hz),
                            str(seconds + 30)], stdout=subprocess.PIPE, text=True)
    try:
        assert pub.stdout.readline().strip() == "ready"
        history = StateHistory()
        src = MocapSource(MocapSourceConfig(zenoh=loopback_config(connect_ports=[zport]),
                                            carrier_body="pad",
                                            pad_offset_body_m=(0.0, 0.0, 0.0)), history)
        ctl = Controller(ControllerConfig(rate_hz=rate_hz,
                                          compensator=CompensatorConfig(kind="shc"),
                                          estimator=EstimatorConfig(kind="kf")))
        sup = Supervisor(SafetyConfig())
        async with VehicleLink(VehicleLinkConfig(url=vehicle.mavsdk_url)) as link:
            await link.wait_healthy()
            await link.configure_params(0.5)
            await link.arm()
            await link.takeoff(1.5)
            await link.wait_until(lambda: link.telemetry.p_enu_m[2] > 1.3, 20, "take-off")
            await src.start()
            await link.start_offboard(lambda: (np.array([1.0, 0, 0, 0]), 0.5))
            n0 = len(vehicle.recorder.attitude_targets)
            period = 1.0 / rate_hz
            ticks: list[tuple[float, float, float]] = []  # (t_tick, t_capture used, thrust)
            t_next = time.monotonic()
            t_end = t_next + seconds
            t_last_capture = math.nan
            while time.monotonic() < t_end:
                t_next += period
                await asyncio.sleep(max(0.0, t_next - time.monotonic()))
                t = time.monotonic()
                for m in src.drain():
                    ctl.measure(m)
                    t_last_capture = m.t_meas_s
                tel = link.telemetry
                fol = tel.follower_state(t)
                cmd, rec = ctl.step(fol)
                out = sup.step(SupervisorInput(
                    t_s=t, p_enu_m=fol.p_enu_m, v_enu_m_s=fol.v_enu_m_s, q_wxyz=fol.q_wxyz,
                    cmd_q_wxyz=cmd.q_wxyz, cmd_thrust_norm=cmd.thrust_norm, cmd_t_s=t,
                    t_pose_s=t_last_capture, t_telemetry_s=tel.t_position_s, logic_q=rec.q))
                # hover-ish: the bench measures timing, it does not land
                link.send_attitude(np.array([1.0, 0, 0, 0]), out.thrust_norm)
                ticks.append((t, t_last_capture, out.thrust_norm))
            await asyncio.sleep(0.1)
            got = list(vehicle.recorder.attitude_targets)[n0:]
            await src.stop()
            with contextlib.suppress(Exception):
                await link.land()
    finally:
        pub.kill()
        pub.wait()
        stub.stop()
    # setpoints arrive in order on loopback; check the pairing by the thrust values (float32)
    m = min(len(got), len(ticks))
    e2e, mismatched = [], 0
    for (_t_tick, t_cap, thrust), rx in zip(ticks[-m:], got[-m:], strict=True):
        if not np.isclose(rx.fields["thrust_norm"], thrust, atol=1e-6):
            mismatched += 1
            continue
        if math.isfinite(t_cap):
            e2e.append(rx.t_mono_s - t_cap)
    tt = np.array([t for t, _, _ in ticks])
    jitter = np.abs(np.diff(tt) - 1.0 / rate_hz)
    e2e_ms = np.array(e2e) * 1000
    return {"rate_hz": rate_hz, "setpoints": len(ticks), "received": len(got),
            "unpaired": mismatched, "e2e_p50_ms": float(np.median(e2e_ms)),
            "e2e_p99_ms": float(np.percentile(e2e_ms, 99)),
            "jitter_p50_ms": float(np.median(jitter) * 1000),
            "jitter_p99_ms": float(np.percentile(jitter, 99) * 1000)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="per loop rate (default 10)")
    ap.add_argument("--pose-rate-hz", type=float, default=240.0,
                    help="mocap publisher rate (default 240)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    r100 = asyncio.run(measure(100.0, args.seconds, args.pose_rate_hz))
    r250 = asyncio.run(measure(250.0, args.seconds, args.pose_rate_hz))
    out = {"e2e_p50_ms": round(r100["e2e_p50_ms"], 2), "e2e_p99_ms": round(r100["e2e_p99_ms"], 2),
           "jitter_p99_ms_100hz": round(r100["jitter_p99_ms"], 2),
           "jitter_p99_ms_250hz": round(r250["jitter_p99_ms"], 2),
           "e2e_p50_ms_250hz": round(r250["e2e_p50_ms"], 2),
           "e2e_p99_ms_250hz": round(r250["e2e_p99_ms"], 2),
           "runs": [r100, r250]}
    if args.json:
        print(json.dumps(out))
    else:
        for r in (r100, r250):
            print(f"{r['rate_hz']:5.0f} Hz: pose → stub e2e median {r['e2e_p50_ms']:.2f} ms, "
                  f"p99 {r['e2e_p99_ms']:.2f} ms; loop jitter median {r['jitter_p50_ms']:.2f} "
                  f"ms, p99 {r['jitter_p99_ms']:.2f} ms ({r['setpoints']} setpoints, "
                  f"{r['received']} received, {r['unpaired']} unpaired)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
