"""``aaal camera-check CONFIG``: open the camera as the flight config says and measure it on a
static pad (aaal_flight/vision/camera_check.py; docs/vision.md "Checking a camera")."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from aaal_flight.resources import arg_type


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "camera-check", help="measure the camera (fps, drops, pad detection, pose noise, "
                             "device latency) as the flight config opens it",
        description="Opens [camera.capture] of the flight config, reads frames for --seconds "
                    "with the pad static in view and reports the achieved frame rate, dropped "
                    "and late frames, the pad detection rate and the pose noise. With "
                    "--latency it also connects to the vehicle ([vehicle]) and estimates the "
                    "camera's exposure-to-timestamp delay while you rock the follower by hand "
                    "over the pad (docs/vision.md). Exit 0 when the pad was detected in at "
                    "least --min-detection of the frames.")
    p.add_argument("config", type=arg_type("config"), help="flight config (camera_only …)")
    p.add_argument("--seconds", type=float, default=10.0, help="how long to read (default 10)")
    p.add_argument("--latency", action="store_true",
                   help="estimate the device latency from the vehicle's attitude stream")
    p.add_argument("--min-detection", type=float, default=0.9,
                   help="detection rate needed for exit 0 (default 0.9)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a flight-config key (repeatable)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(func=run)


# consecutive failed reads that end the check early (the end of a file, a camera gone)
_GIVE_UP_READS = 50


@dataclass
class CheckReport:
    capture: dict[str, Any] = field(default_factory=dict)  # what the driver granted
    frames: int = 0
    seconds: float = 0.0
    fps: float = 0.0
    dropped: int = 0
    late: int = 0
    read_failures: int = 0
    stamps_refused: int = 0
    detected: int = 0
    detection_rate: float = 0.0
    pose_noise_m: float | None = None
    latency: dict[str, float | int] | None = None
    latency_error: str | None = None


def collect(grabber, detector, seconds: float, clock: Callable[[], float],
            state_at=None):
    """Read frames for ``seconds`` (on ``clock``) and detect the pad in each; returns the
    report (without latency) and the sightings. ``state_at(t)`` (a StateHistory's ``at``)
    gives the attitude used by the detector's regions of interest."""
    from aaal_flight.vision.camera_check import Sighting, pose_noise_m
    rep = CheckReport()
    info = grabber.open()
    rep.capture = asdict(info)
    sightings: list[Sighting] = []
    t0 = clock()
    failing = 0
    try:
        while clock() - t0 < seconds and failing < _GIVE_UP_READS:
            frame = grabber.read()
            if frame is None:
                failing += 1
                continue
            failing = 0
            rep.frames += 1
            st = state_at(frame.t_capture_s) if state_at is not None else None
            det = detector.detect(frame.image, frame.t_capture_s,
                                  None if st is None else st.q_wxyz)
            if det is not None:
                sightings.append(Sighting(frame.t_capture_s, det.p_pad_body_m, det.p_pad_cam_m))
    finally:
        grabber.close()
    rep.seconds = clock() - t0
    c = grabber.counters
    rep.dropped, rep.late, rep.read_failures = c.dropped, c.late, c.read_failures
    rep.stamps_refused = c.stamps_refused
    rep.fps = rep.frames / rep.seconds if rep.seconds > 0 else 0.0
    rep.detected = len(sightings)
    rep.detection_rate = rep.detected / rep.frames if rep.frames else 0.0
    rep.pose_noise_m = pose_noise_m(sightings)
    return rep, sightings


async def _check(cfg, args) -> CheckReport:
    from aaal_flight.core.types import FollowerState
    from aaal_flight.edges.state_history import StateHistory
    from aaal_flight.vision.calibration import read_calibration
    from aaal_flight.vision.camera_check import estimate_latency
    from aaal_flight.vision.capture import fit_camera_to_frame, make_grabber
    from aaal_flight.vision.detector import PadDetector

    cam_cfg = cfg.camera
    camera = cam_cfg.camera
    if cam_cfg.calibration_file:
        camera = read_calibration(cam_cfg.calibration_file).apply_to(camera)
    grabber = make_grabber(cam_cfg.capture)
    history = StateHistory(span_s=args.seconds + 5.0, maxlen=int(300 * (args.seconds + 5)))
    link = None
    if args.latency:
        import numpy as np

        from aaal_flight.edges.vehicle_link import VehicleLink
        q_unused = np.array([1.0, 0.0, 0.0, 0.0])
        link = VehicleLink(cfg.vehicle, on_attitude=history.add_attitude,
                           on_position=lambda t, p, v: history.add_position(
                               FollowerState(t, p, v, q_unused)))
        await link.connect()
    try:
        # the detector must know the frame size the driver grants: open once to see it
        info = await asyncio.to_thread(grabber.open)
        grabber.close()
        camera, note = fit_camera_to_frame(camera, info.width_px, info.height_px)
        if note and not args.json:
            print(f"camera-check: {note}", file=sys.stderr)
        detector = PadDetector(camera=camera, layout=cam_cfg.layout)
        grabber = make_grabber(cam_cfg.capture)
        rep, sightings = await asyncio.to_thread(
            collect, grabber, detector, args.seconds, time.monotonic,
            history.at if args.latency else None)
        if args.latency:
            try:
                rep.latency = estimate_latency(sightings, history.at).as_dict()
            except ValueError as exc:
                rep.latency_error = str(exc)
        return rep
    finally:
        if link is not None:
            await link.close()


def run(args: argparse.Namespace) -> int:
    from aaal_flight.follower.config import load_flight_config
    from aaal_flight.vision.capture import CaptureError
    cfg = load_flight_config(args.config, args.overrides)
    try:
        rep = asyncio.run(_check(cfg, args))
    except CaptureError as exc:
        if args.json:
            print(json.dumps({"ok": False, "error": str(exc)}))
        else:
            print(f"aaal camera-check: {exc}", file=sys.stderr)
        return 1
    ok = rep.detection_rate >= args.min_detection and rep.latency_error is None
    if args.json:
        print(json.dumps({"ok": ok, **asdict(rep)}))
    else:
        c = rep.capture
        print(f"camera   {c.get('backend')} {c.get('width_px')}x{c.get('height_px')} "
              f"{c.get('pixel_format')} asked {cfg.camera.capture.fps:g} fps, exposure "
              f"{c.get('exposure')}, driver stamps {'yes' if c.get('driver_stamps') else 'no'}")
        print(f"frames   {rep.frames} in {rep.seconds:.1f} s = {rep.fps:.1f} fps; dropped "
              f"{rep.dropped}, late {rep.late}, read failures {rep.read_failures}, driver "
              f"stamps refused {rep.stamps_refused}")
        noise = "n/a" if rep.pose_noise_m is None else f"{rep.pose_noise_m * 1000:.1f} mm RMS"
        print(f"pad      detected in {rep.detection_rate:.0%} of frames; pose noise {noise}")
        if rep.latency is not None:
            print(f"latency  {rep.latency['latency_s'] * 1000:.1f} ms (pad spread "
                  f"{rep.latency['spread_m'] * 1000:.1f} mm, "
                  f"{rep.latency['spread_at_zero_m'] * 1000:.1f} mm uncorrected): add it to "
                  "camera.capture.device_latency_s")
        if rep.latency_error:
            print(f"latency  not estimated: {rep.latency_error}")
    return 0 if ok else 1
