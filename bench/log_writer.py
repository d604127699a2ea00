#!/usr/bin/env python3
"""The flight log writer's CPU share at the flight's rates: 100 Hz ticks (the app's tick row,
the replay's tick input, poses, the PX4 clock), 120 Hz mocap samples and 30 Hz camera frames
(640×480 BGR, JPEG-encoded by the writer thread), for ``--seconds`` of wall time.

The writer thread's CPU time comes from its own clock (``pthread_getcpuclockid``); the share is
that over the wall time, and beside it the CPU the *calling* thread spent queueing (what the
control loop pays per tick). The baseline in the same run is the same feed without frames.

    .venv/bin/python bench/log_writer.py [--seconds 20] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from aaal_flight.log.writer import FlightLog
from mocap.streams.schema import PoseMessage


def _row(k: int, t: float) -> dict:
    row = {"t_s": t, "q": 1}
    for name in ("p_f", "v_f", "p_t", "v_t", "a_t", "e_p", "e_v", "u_v", "u_a", "u_a_wanted",
                 "a_d_hat"):
        for a in "xyz":
            row[f"{name}_{a}"] = 0.1 * k + 0.01
    for name in ("q_f", "cmd_q", "out_q"):
        for a in "wxyz":
            row[f"{name}_{a}"] = 0.5
    row.update({"cmd_thrust": 0.5, "out_thrust": 0.5, "tilt_deg": 3.0, "action": "NONE",
                "source": "controller", "triggers": "", "t_pose_s": t - 0.004,
                "t_telemetry_s": t - 0.002, "flight_mode": "OFFBOARD", "armed": 1})
    return row


def _tick_input(t: float) -> dict:
    v = [0.1, 0.2, 0.3]
    return {"t_s": t, "follower": {"t_s": t, "p_enu_m": v, "v_enu_m_s": v,
                                   "q_wxyz": [1.0, 0.0, 0.0, 0.0]},
            "source": {"t_pose_s": t, "t_camera_s": None, "t_marker_s": None},
            "link": {"t_telemetry_s": t, "armed": True, "connected": True,
                     "ground_link_ok": True, "battery_frac": 0.8},
            "measurements": [], "operator_commands": [], "approach_allowed": True,
            "t_landing_start_s": 1.0, "signal_abort": False,
            "setpoint": {"t_s": t, "q_wxyz": [1.0, 0.0, 0.0, 0.0], "thrust_norm": 0.5},
            "action": "NONE"}


def arena_frame(rng: np.random.Generator) -> np.ndarray:
    # a lit arena floor: gradients, a pad-like square, sensor noise (JPEG size like a real view)
    y, x = np.mgrid[0:480, 0:640]
    img = np.stack([(x * 0.3 + y * 0.1) % 255, (y * 0.4) % 255, (x * 0.2) % 255], axis=-1)
    img[180:300, 260:380] = 240
    img = img + rng.normal(0, 6, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def run(seconds: float, frames: bool) -> dict:
    rng = np.random.default_rng(1)
    images = [arena_frame(rng) for _ in range(8)]
    with tempfile.TemporaryDirectory() as d:
        log = FlightLog(Path(d) / "f", meta={"bench": True})
        cid = time.pthread_getcpuclockid(log._thread.ident)
        w0, c0 = time.monotonic(), time.clock_gettime(cid)
        queued_cpu = 0.0  # the caller's CPU inside the log's calls only
        k = n_frames = n_mocap = 0
        t_next = w0
        while time.monotonic() - w0 < seconds:
            t_next += 0.01
            time.sleep(max(0.0, t_next - time.monotonic()))
            t = time.monotonic()
            row, inp = _row(k, t), _tick_input(t)
            samples = []
            while n_mocap < (t - w0) * 120.0:
                samples.append(PoseMessage("pad", t - 0.004, (0.1, 0.2, 1.0),
                                           (1.0, 0.0, 0.0, 0.0), seq=n_mocap))
                n_mocap += 1
            c = time.thread_time()
            log.tick(row)
            log.record("/aaal/tick_input", t, inp, "aaal.TickInput")
            log.vehicle_clock(t, 1000.0 + 1e-7 * k)
            for m in samples:
                log.mocap_sample(m)
            while frames and n_frames < (t - w0) * 30.0:
                log.camera_frame(t - 0.05, n_frames, images[n_frames % len(images)])
                n_frames += 1
            queued_cpu += time.thread_time() - c
            k += 1
        log.wait_written(30.0)
        wall = time.monotonic() - w0
        cpu = time.clock_gettime(cid) - c0
        log.close()
        size = (Path(d) / "f" / "flight.mcap").stat().st_size
    return {"frames": frames, "wall_s": round(wall, 2), "ticks": k, "camera_frames": n_frames,
            "mocap_samples": n_mocap, "writer_cpu_share": round(cpu / wall, 4),
            "caller_cpu_us_per_tick": round(queued_cpu / max(k, 1) * 1e6, 1),
            "bytes_per_minute": int(size / wall * 60), "lost_rows": log.lost_rows,
            "dropped": log.dropped, "failed": log.failed}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    base = run(args.seconds, frames=False)
    cam = run(args.seconds, frames=True)
    out = {"no_frames": base, "frames_30hz": cam,
           "writer_cpu_share_ratio": round(cam["writer_cpu_share"]
                                           / max(base["writer_cpu_share"], 1e-9), 2)}
    if args.json:
        print(json.dumps(out))
    else:
        for name, r in (("100 Hz ticks + 120 Hz mocap", base), ("  + 30 Hz frames", cam)):
            print(f"{name:<30} writer thread {100 * r['writer_cpu_share']:.1f} % of one core, "
                  f"caller {r['caller_cpu_us_per_tick']:.0f} µs/tick, "
                  f"{r['bytes_per_minute'] / 1e6:.1f} MB/min, lost {r['lost_rows']}")
        print(f"frames cost {out['writer_cpu_share_ratio']}× the writer CPU of the baseline")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
