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
    .venv/bin/python bench/latency.py --log-compare [--seconds 30] [--json]

``--log-compare``: the 100 Hz loop twice in one run, flight log off then on (what the app
records per tick, every mocap sample, 30 Hz camera frames): its period p99 and their ratio.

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
import tempfile
import textwrap
import threading
import time

import numpy as np

from aaal_flight.core.config import CompensatorConfig, ControllerConfig, EstimatorConfig
from aaal_flight.edges.pose_sources import MocapSource, MocapSourceConfig
from aaal_flight.edges.state_history import StateHistory
from aaal_flight.edges.vehicle_link import VehicleLink, VehicleLinkConfig
from aaal_flight.log.writer import flatten
from aaal_flight.loop.build import make_controller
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


def _frames_into(log, stop: threading.Event) -> None:
    """30 Hz camera frames (640×480) into the flight log, as a camera flight's grab thread."""
    from log_writer import arena_frame  # bench/log_writer.py: a lit floor with a pad, noise
    img = arena_frame(np.random.default_rng(0))
    k, t0 = 0, time.monotonic()
    while not stop.is_set():
        log.camera_frame(time.monotonic(), k, img)
        k += 1
        time.sleep(max(0.0, t0 + k / 30.0 - time.monotonic()))


async def measure(rate_hz: float, seconds: float, pose_rate_hz: float,
                  log_dir: str | None = None) -> dict:
    """One run; with ``log_dir`` the flight log records what the app records (tick rows, tick
    inputs, every mocap sample, the PX4 clock) plus 30 Hz camera frames."""
    log = None
    if log_dir is not None:
        from aaal_flight.log.writer import FlightLog
        log = FlightLog(log_dir, meta={"bench": "latency"})
    frames_stop = threading.Event()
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
        src.recorder = log
        feeder = None
        if log is not None:
            feeder = threading.Thread(target=_frames_into, args=(log, frames_stop),
                                      daemon=True)
            feeder.start()
        ctl = make_controller(ControllerConfig(rate_hz=rate_hz,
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
                    t_pose_s=t_last_capture, t_telemetry_s=tel.t_position_s,
                    t_attitude_s=tel.t_attitude_s, t_heartbeat_s=tel.t_heartbeat_s,
                    t_flight_mode_s=tel.t_flight_mode_s, logic_q=rec.q))
                # hover-ish: the bench measures timing, it does not land
                link.send_attitude(np.array([1.0, 0, 0, 0]), out.thrust_norm)
                ticks.append((t, t_last_capture, out.thrust_norm))
                if log is not None:  # the app's per-tick records (row, tick input, clock)
                    row: dict = {"t_s": t, "q": rec.q, "out_thrust": out.thrust_norm}
                    for name, v in (("p_f", fol.p_enu_m), ("v_f", fol.v_enu_m_s),
                                    ("q_f", fol.q_wxyz), ("e_p", rec.e_p), ("e_v", rec.e_v),
                                    ("u_a", rec.u_a), ("a_d_hat", rec.a_d_hat)):
                        flatten(name, v, row)
                    log.tick(row)
                    log.record("/aaal/tick_input", t, {"t_s": t, "row": row}, "aaal.TickInput")
                    log.vehicle_clock(t, link.vehicle_clock.offset_s)
            await asyncio.sleep(0.1)
            got = list(vehicle.recorder.attitude_targets)[n0:]
            await src.stop()
            with contextlib.suppress(Exception):
                await link.land()
    finally:
        frames_stop.set()
        pub.kill()
        pub.wait()
        stub.stop()
        if log is not None:
            log.close()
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
    periods = np.diff(tt)
    return {"rate_hz": rate_hz, "logging": log is not None,
            "period_p99_ms": float(np.percentile(periods, 99) * 1000),
            "log_failed": None if log is None else log.failed,
            "log_lost_rows": 0 if log is None else log.lost_rows,
            "setpoints": len(ticks), "received": len(got),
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
    ap.add_argument("--log-compare", action="store_true",
                    help="only 100 Hz, twice in this run: flight log off, then on (tick rows, "
                    "tick inputs, every mocap sample, 30 Hz 640×480 frames); prints the loop "
                    "period p99 of each and their ratio")
    args = ap.parse_args(argv)
    if args.log_compare:
        with tempfile.TemporaryDirectory() as d:
            off = asyncio.run(measure(100.0, args.seconds, args.pose_rate_hz))
            on = asyncio.run(measure(100.0, args.seconds, args.pose_rate_hz, f"{d}/log"))
        out = {"period_p99_ms_log_off": round(off["period_p99_ms"], 2),
               "period_p99_ms_log_on": round(on["period_p99_ms"], 2),
               "period_p99_ratio_on_off": round(on["period_p99_ms"] / off["period_p99_ms"], 3),
               "jitter_p99_ms_log_off": round(off["jitter_p99_ms"], 2),
               "jitter_p99_ms_log_on": round(on["jitter_p99_ms"], 2), "runs": [off, on]}
        if args.json:
            print(json.dumps(out))
        else:
            print(f"100 Hz loop period p99: log off {out['period_p99_ms_log_off']:.2f} ms, "
                  f"log on {out['period_p99_ms_log_on']:.2f} ms "
                  f"(ratio {out['period_p99_ratio_on_off']}); jitter p99 "
                  f"{out['jitter_p99_ms_log_off']:.2f} → {out['jitter_p99_ms_log_on']:.2f} ms; "
                  f"log lost rows {on['log_lost_rows']}, failed {on['log_failed']}")
        return 0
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
