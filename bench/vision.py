"""Pad detection through the stub renderer: detection rate, position error and time vs distance.

For each resolution (640×480, 1280×720: same lens, same field of view), distance from the
camera to the landing point (0.1–3 m) and image condition (clean; motion blur + noise +
exposure change), renders ``--frames`` views with random follower tilt (up to ``--tilt-deg``),
yaw and lateral offset (landing point kept in view), runs the app's detector on each and
reports the detection rate, the world position error of the pad (p50/p90, mm) and the
detector's time per frame (p50, ms). Two modes: ``independent`` (every frame on its own, the
detector reset: a cold search each time) and ``tracked`` (a 30 Hz sequence per row, as in
flight: regions of interest from the previous pose). ``--json`` prints a list of objects with
``resolution``, ``distance_m``, ``condition``, ``mode``, ``detection_rate``,
``position_error_mm_p50``, ``position_error_mm_p90``, ``error_pct_of_distance_p90``,
``time_ms_p50`` (wall), ``cpu_ms_p50``/``cpu_ms_p90`` (process CPU time, steadier on a
shared machine), ``roi_frames`` and ``roi_fallbacks``.
``--landing SCENARIO`` instead runs one simulated landing with camera sensing (the
simulator's ``CameraSensing``) and prints the detection timeline: every camera frame with
the true camera height above the pad, whether the pad was in view, detected, which markers,
and the error; ``--json`` then prints ``{"frames": [...], "summary": {...}}``.
Not a test: run it on purpose and quote it.
"""

from __future__ import annotations

import argparse
import json
import time

import cv2
import numpy as np

from aaal_flight.vision.detector import PadDetector
from aaal_flight.vision.world import pad_position_world
from mocap.base.frames import quat_multiply, quat_to_rotmat
from mocap.scene.pad import CameraModel, PadLayout
from sim_stub.camera_render import CameraRenderer, RenderEffects, camera_pose_world

DISTANCES_M = (0.1, 0.15, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0)
RESOLUTIONS = ((640, 480), (1280, 720))
# "independent": every frame on its own (detector reset: a cold full-frame search each
# time); "tracked": a 30 Hz sequence per row, as in flight (region of interest from the
# previous pose, whole frame when lost; the row's first frame is cold).
MODES = ("independent", "tracked")


def _q(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * a])


def _conditions(rng: np.random.Generator) -> dict[str, RenderEffects]:
    return {
        "clean": RenderEffects(),
        "blur": RenderEffects(blur_length_px=3.0, blur_angle_rad=float(rng.uniform(0, np.pi)),
                              noise_sigma_grey=2.0, exposure_gain=0.7),
    }


def _pose(rng: np.random.Generator, cam: CameraModel, p_pad: np.ndarray, q_pad: np.ndarray,
          distance_m: float, tilt_max_rad: float, yaw: float | None = None
          ) -> tuple[np.ndarray, np.ndarray]:
    """Follower pose with the landing point ``distance_m`` from the camera and in view."""
    yaw = rng.uniform(-np.pi, np.pi) if yaw is None else yaw
    tilt_axis = np.array([np.cos(rng.uniform(0, 2 * np.pi)), np.sin(rng.uniform(0, 2 * np.pi)),
                          0.0])
    q_f = quat_multiply(_q(np.array([0, 0, 1.0]), yaw),
                        _q(tilt_axis, rng.uniform(0, tilt_max_rad)))
    # Line of sight to the landing point: within 60 % of the half field of view of the
    # optical axis, so it is in the image; at 0.1 m the 40 mm marker must be whole: 25 %.
    half_fov = np.arctan2(cam.height_px / 2, cam.fy_px)
    frac = 0.25 if distance_m < 0.15 else 0.6
    a, b = rng.uniform(-1, 1, 2) * np.tan(half_fov) * frac
    los_cam = np.array([a, b, 1.0]) / np.linalg.norm([a, b, 1.0])
    _, r_wc = camera_pose_world(cam, np.zeros(3), q_f)
    p_cam = p_pad - r_wc @ los_cam * distance_m
    r_wb = quat_to_rotmat(q_f)
    return p_cam - r_wb @ cam.t_body_cam, q_f


def _slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    d = float(q0 @ q1)
    if d < 0.0:
        q1, d = -q1, -d
    a = np.arccos(min(d, 1.0))
    if a < 1e-9:
        return q0
    return (np.sin((1 - s) * a) * q0 + np.sin(s * a) * q1) / np.sin(a)


def _poses(rng: np.random.Generator, cam: CameraModel, p_pad: np.ndarray, q_pad: np.ndarray,
           distance_m: float, tilt_max_rad: float, frames: int, mode: str
           ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Independent random poses, or (``tracked``) a 30 Hz sequence gliding from one random
    pose to another over the row (40 frames: 1.3 s for up to 25° of tilt change, 60° of yaw
    and the landing point's sweep across 60 % of the view)."""
    if mode == "independent":
        return [_pose(rng, cam, p_pad, q_pad, distance_m, tilt_max_rad) for _ in range(frames)]
    yaw = rng.uniform(-np.pi, np.pi)
    (pa, qa), (pb, qb) = (_pose(rng, cam, p_pad, q_pad, distance_m, tilt_max_rad,
                                yaw + rng.uniform(-np.pi / 6, np.pi / 6)) for _ in range(2))
    out = []
    for k in range(frames):
        s = k / max(frames - 1, 1)
        out.append((pa + s * (pb - pa), _slerp(qa, qb, s)))
    return out


def run(frames: int, tilt_deg: float, seed: int, modes: tuple[str, ...] = MODES,
        resolutions: tuple[tuple[int, int], ...] = RESOLUTIONS,
        distances: tuple[float, ...] = DISTANCES_M) -> list[dict]:
    rng = np.random.default_rng(seed)
    layout = PadLayout()
    p_pad = np.array([1.0, 2.0, 1.2])
    q_pad = _q(np.array([0, 0, 1.0]), 0.4)
    rows = []
    for (w, h), mode in ((r, m) for r in resolutions for m in modes):
        cam = CameraModel().resized(w, h)
        renderer = CameraRenderer(cam, layout, rng=rng)
        detector = PadDetector(cam, layout)
        for name, eff in _conditions(rng).items():
            for d in distances:
                errs, times, cpu = [], [], []
                hits = 0
                detector.reset()
                roi0, fb0 = detector.roi_searches, detector.roi_fallbacks
                for k, (p_f, q_f) in enumerate(_poses(rng, cam, p_pad, q_pad, d,
                                                      np.radians(tilt_deg), frames, mode)):
                    t_img = k / 30.0
                    img = renderer.render(t_img, p_f, q_f, p_pad, q_pad, effects=eff).image
                    if mode == "independent":
                        detector.reset()
                    t0, c0 = time.perf_counter(), time.process_time()
                    det = detector.detect(img, t_img, q_f)
                    times.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)
                    if det is None:
                        continue
                    hits += 1
                    p_w = pad_position_world(p_f, q_f, det.p_pad_body_m)
                    errs.append(float(np.linalg.norm(p_w - p_pad)))
                e = np.array(errs) * 1e3 if errs else np.array([np.nan])
                rows.append({
                    "resolution": f"{w}x{h}", "distance_m": d, "condition": name,
                    "mode": mode,
                    "detection_rate": hits / frames,
                    "position_error_mm_p50": float(np.percentile(e, 50)),
                    "position_error_mm_p90": float(np.percentile(e, 90)),
                    "error_pct_of_distance_p90": float(np.percentile(e, 90)) / (d * 10.0),
                    "time_ms_p50": float(np.median(times)) * 1e3,
                    # CPU time of the process (all OpenCV threads): less disturbed than the
                    # wall time when other jobs share the cores
                    "cpu_ms_p50": float(np.median(cpu)) * 1e3,
                    "cpu_ms_p90": float(np.percentile(cpu, 90)) * 1e3,
                    # frames searched in a region of interest first, and the share of those
                    # that needed the whole frame after all
                    "roi_frames": detector.roi_searches - roi0,
                    "roi_fallbacks": detector.roi_fallbacks - fb0,
                })
    return rows


def landing_timeline(scenario: str, overrides: list[str]) -> tuple[list[dict], dict]:
    """One camera landing of the simulator, with every frame's detection recorded."""
    from aaal_flight.sim import camera_sensing
    from aaal_flight.sim.runner import run_landing
    from aaal_flight.sim.scenario import load_scenario

    scn = load_scenario(scenario, overrides)
    if scn.sensing.kind != "camera":
        raise SystemExit(f"{scenario}: sensing.kind is {scn.sensing.kind!r}, expected camera")
    frames: list[dict] = []
    current: dict = {}
    orig_poll = camera_sensing.CameraSensing.poll
    orig_detect = PadDetector.detect

    def poll(self, t_s, follower, carrier):  # noqa: ANN001 - instrumentation only
        due = self._clock.next_s <= t_s + 1e-12
        if due:
            p_wc, _ = camera_pose_world(self._cfg.model, follower.p_enu_m, follower.q_wxyz)
            current.clear()
            current.update(t_s=t_s, height_m=float(p_wc[2] - carrier.p_enu_m[2]),
                           in_view=False, detected=False, ids=[], error_mm=None,
                           p_true=carrier.p_enu_m.copy(), p_f=follower.p_enu_m.copy(),
                           q_f=follower.q_wxyz.copy())
        out = orig_poll(self, t_s, follower, carrier)
        if due:
            row = {k: v for k, v in current.items() if k not in ("p_true", "p_f", "q_f")}
            frames.append(row)
        return out

    def detect(self, image, t_image_s, q_follower_wxyz=None):  # noqa: ANN001
        det = orig_detect(self, image, t_image_s, q_follower_wxyz)
        current["in_view"] = True
        if det is not None:
            p_w = pad_position_world(current["p_f"], current["q_f"], det.p_pad_body_m)
            current.update(detected=True, ids=list(det.marker_ids),
                           error_mm=float(np.linalg.norm(p_w - current["p_true"])) * 1e3)
        return det

    camera_sensing.CameraSensing.poll = poll
    PadDetector.detect = detect
    try:
        res = run_landing(scn)
    finally:
        camera_sensing.CameraSensing.poll = orig_poll
        PadDetector.detect = orig_detect
    last = [f for f in frames if f["height_m"] <= 0.5]
    summary = {**res.to_json(), "frames": len(frames),
               "frames_in_view": sum(f["in_view"] for f in frames),
               "frames_detected": sum(f["detected"] for f in frames),
               "last_0_5_m_frames": len(last),
               "last_0_5_m_detected": sum(f["detected"] for f in last)}
    return frames, summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40, help="frames per row (default: 40)")
    ap.add_argument("--tilt-deg", type=float, default=25.0,
                    help="largest follower tilt (default: 25)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--landing", metavar="SCENARIO",
                    help="print the detection timeline of one simulated camera landing")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override for --landing")
    ap.add_argument("--mode", choices=MODES, action="append",
                    help="independent frames or tracked sequences (default: both)")
    ap.add_argument("--resolution", choices=[f"{w}x{h}" for w, h in RESOLUTIONS],
                    action="append", help="only this resolution (default: all)")
    ap.add_argument("--distance", type=float, action="append", metavar="M",
                    help="only this distance (default: 0.1 to 3 m)")
    ap.add_argument("--threads", type=int, default=-1,
                    help="cv2.setNumThreads (default: OpenCV's own choice)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    if args.threads >= 0:
        cv2.setNumThreads(args.threads)
    if args.landing:
        frames, summary = landing_timeline(args.landing, args.set)
        if args.json:
            print(json.dumps({"frames": frames, "summary": summary}))
            return 0
        print(f"{'t s':>6} {'h m':>6} {'view':>4} {'det':>3} {'err mm':>7}  markers")
        for f in frames:
            err = "" if f["error_mm"] is None else f"{f['error_mm']:7.2f}"
            print(f"{f['t_s']:6.3f} {f['height_m']:6.3f} {'y' if f['in_view'] else '-':>4} "
                  f"{'y' if f['detected'] else '-':>3} {err:>7}  {f['ids']}")
        print(json.dumps(summary))
        return 0
    res = tuple(r for r in RESOLUTIONS if args.resolution is None
                or f"{r[0]}x{r[1]}" in args.resolution)
    rows = run(args.frames, args.tilt_deg, args.seed, tuple(args.mode or MODES), res,
               tuple(args.distance or DISTANCES_M))
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'res':>9} {'mode':>11} {'cond':>5} {'dist m':>6} {'det %':>6} {'err p50 mm':>10} "
          f"{'err p90 mm':>10} {'p90 %d':>6} {'ms p50':>6} {'cpu p50':>7} {'cpu p90':>7} "
          f"{'roi':>4} {'fallb':>5}")
    for r in rows:
        print(f"{r['resolution']:>9} {r['mode']:>11} {r['condition']:>5} "
              f"{r['distance_m']:6.2f} "
              f"{100 * r['detection_rate']:6.1f} {r['position_error_mm_p50']:10.2f} "
              f"{r['position_error_mm_p90']:10.2f} {r['error_pct_of_distance_p90']:6.2f} "
              f"{r['time_ms_p50']:6.2f} {r['cpu_ms_p50']:7.2f} {r['cpu_ms_p90']:7.2f} "
              f"{r['roi_frames']:4d} {r['roi_fallbacks']:5d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
