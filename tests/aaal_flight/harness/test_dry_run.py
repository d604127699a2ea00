"""The dry run end to end: stub world process, carrier flown through MAVLink, the app over
MAVSDK + Zenoh. One landing per pose source (the issue's CI minimum)."""

import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from aaal_flight.carrier.plan import validate_trajectory
from aaal_flight.harness.dry_run import (
    DryRunOptions,
    carrier_config,
    carrier_flight_config,
    dry_run,
    flight_config,
    reason_with_carrier,
)
from aaal_flight.log.reader import iter_messages
from aaal_flight.log.replay import replay
from aaal_flight.log.writer import read_events, read_ticks
from mocap.scene.trajectory import Carrier

DOCS = Path(__file__).resolve().parents[3] / "docs" / "layouts"


def _layout_fields() -> set[tuple[str, str]]:
    """(topic, field) of every plotted path of the shipped Foxglove and PlotJuggler layouts."""
    fox = json.loads((DOCS / "foxglove.json").read_text())
    paths = [p["value"] for cfg in fox["configById"].values() for p in cfg.get("paths", [])]
    out = {tuple(re.sub(r"\[\d+\]$", "", v).rsplit(".", 1)) for v in paths}
    pj = (DOCS / "plotjuggler.xml").read_text()
    for name in re.findall(r'curve [^>]*name="([^"]+)"', pj):
        topic, field = re.sub(r"\[\d+\]$", "", name).rsplit("/", 1)
        out.add((topic, field))
    return out


def _check_layouts_against(log_dir: str) -> None:
    fields: dict[str, set[str]] = {}
    for m in iter_messages(log_dir):
        if m.topic not in fields:
            fields[m.topic] = set(m.json())
    for topic, field in _layout_fields():
        assert topic in fields, f"layout topic {topic} not in the log"
        assert field in fields[topic], f"layout field {topic}.{field} not in the log"


@pytest.mark.slow
async def test_that_a_mocap_dry_run_lands_on_the_circling_carrier(tmp_path):
    res = await dry_run(DryRunOptions(source="mocap", compensator="shc", omega_rad_s=0.6,
                                      log_dir=str(tmp_path)))
    f = res.flight
    follower = next(v for v in res.stub["vehicles"] if v["name"] == "follower")
    assert not follower["crashed"], follower
    # the logged inputs through the same tick again: the setpoints to the last bit (on any
    # machine: the replay does not depend on its speed)
    same = replay(f.log_dir)
    assert same.ticks == f.ticks and same.measurements > 0
    assert same.max_setpoint_diff <= 1e-9 and same.setpoints_missing == 0
    other = replay(f.log_dir, ["controller.estimator.kind=aise"])
    assert other.ticks == f.ticks and other.max_setpoint_diff > 1e-4
    if res.loaded and not f.landed:
        # others took the CPU: the landing is no verdict on the app (docs/testing.md), a safe
        # end is — its supervisor's or its loop watchdog's, PX4 landing or holding
        assert f.reason.startswith(("abort:", "PX4 left offboard")), f.reason
        assert follower["mode"] in ("LAND", "HOLD") or not follower["armed"], follower
        warnings.warn(f"mocap dry run on a loaded machine ({res.machine.foreign_cores:.2f} "
                      f"cores taken by others): not landed ({f.reason})", stacklevel=1)
        return
    assert f.landed, f.reason
    assert f.touchdown_error_m <= 0.15 and abs(f.touchdown_vz_m_s) <= 1.0
    assert res.carrier["outcome"] == "landed"
    # the stub world's own verdict (its final stats on SIGINT): follower disarmed
    assert not follower["armed"]
    ticks = read_ticks(f.log_dir)
    assert ticks["q"][-1] == 2 and len(ticks["t_s"]) == f.ticks
    kinds = [e["kind"] for e in read_events(f.log_dir)]
    assert "landed" in kinds and kinds[-1] == "summary"
    # the carrier really was moving when the follower landed on it
    speed = (ticks["v_t_x"][-1] ** 2 + ticks["v_t_y"][-1] ** 2) ** 0.5
    assert speed > 0.4
    # every mocap sample the app received is kept, and the layouts plot what the log has
    assert sum(1 for _ in iter_messages(f.log_dir, ["/mocap/pad"])) > 5 * f.ticks // 10
    # ... and the follower's own mocap pose (PX4 on external vision: the EV subscriber's)
    n_own = sum(1 for _ in iter_messages(f.log_dir, ["/follower/mocap"]))
    assert n_own == f.follower_mocap["logged"] > 5 * f.ticks // 10, f.follower_mocap
    _check_layouts_against(f.log_dir)


@pytest.mark.slow
def test_that_a_camera_dry_run_lands_through_the_cli_and_prints_json(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "aaal_flight", "dry-run", "--source", "camera", "--estimator",
         "kf", "--omega-rad-s", "0.5", "--log-dir", str(tmp_path), "--json",
         "--set", "log.camera_format=png"],  # lossless frames: re-detection is exact
        capture_output=True, text=True, timeout=240)
    # the summary (stdout) says why a flight did not land; the progress (stderr) says when
    lines = out.stdout.strip().splitlines()
    assert lines and out.returncode in (0, 1), f"{out.stdout[-3000:]}\n{out.stderr[-2000:]}"
    d = json.loads(lines[-1])
    for key in ("landed", "landing_time_s", "touchdown_error_m", "touchdown_vz_m_s",
                "max_tilt_deg", "reason", "machine", "machine_loaded"):
        assert key in d
    log_dir = tmp_path / d["log_dir"].split("/")[-1]
    follower = next(v for v in d["stub"]["vehicles"] if v["name"] == "follower")
    assert not follower["crashed"], follower
    # What does not depend on the machine's speed holds on any machine: the camera's
    # detections went to the estimator as measurements, so the replay is exact, and the
    # detector sees the logged frames again (--set camera.…): with the frames kept as PNG and
    # the detector's inputs logged, an unchanged detector key gives back every setpoint
    # (frames before the first tick too: docs/flight-log.md "Replay")
    c = d["source_counters"]
    same = replay(log_dir)
    assert same.ticks == d["ticks"] and same.max_setpoint_diff <= 1e-9
    frames = sum(1 for _ in iter_messages(log_dir, ["/camera/image"]))
    assert frames >= c["frames_processed"]
    again = replay(log_dir, ["camera.layout.dictionary=DICT_4X4_100"])
    assert again.redetect_mode == "exact" and again.redetect_missing == 0
    assert again.redetect_lossy == 0 and again.redetected >= c["frames_detected"] - 1
    assert again.ticks == d["ticks"] and again.setpoints_missing == 0
    assert again.max_setpoint_diff <= 1e-9, again.as_dict()
    if d["machine_loaded"]:
        # Others took the CPU (a spinning process per core takes ~0.8 of two cores: the
        # stub world and the app fall behind real time and the pad's frames come late). The
        # landing is then no verdict on the app (docs/testing.md); that it ended safely is:
        # landed, or aborted by its supervisor with PX4 landing or holding, and no crash.
        if not d["landed"]:
            assert out.returncode == 1 and d["reason"].startswith("abort:"), d["reason"]
            assert follower["mode"] in ("LAND", "HOLD") or not follower["armed"], follower
        warnings.warn(f"camera dry run on a loaded machine ({d['machine']['foreign_cores']:.2f}"
                      f" cores taken by others): landed={d['landed']}, landing not required",
                      stacklevel=1)
        return
    assert out.returncode == 0, f"{out.stdout[-3000:]}\n{out.stderr[-2000:]}"
    assert d["landed"] and d["touchdown_error_m"] <= 0.15
    # detections are placed with the attitude interpolated at their capture time, not held
    # from before it (held, the carrier-velocity estimate swung by up to 2 m/s: flight-app.md)
    assert c["frames_detected"] > 50 and c["frames_state_held"] < 0.1 * c["frames_detected"]
    assert (log_dir / "report" / "top_view.png").exists()
    # the carrier starts only once the follower's control loop flies (issue 17 item 5): when
    # it started at the gate, it ramped through the ~1.4 s of the offboard pre-stream with
    # nobody tracking (0.16 m off and 0.23 m/s at 0.5 rad/s; at 1.5 rad/s the pad was 0.54 m
    # off and leaving the view when control began)
    ticks = read_ticks(log_dir)
    p0 = Carrier(carrier_config(DryRunOptions(omega_rad_s=0.5))).sample(0.0).p_enu_m
    off = ((ticks["p_t_x"][0] - p0[0]) ** 2 + (ticks["p_t_y"][0] - p0[1]) ** 2) ** 0.5
    assert off < 0.05, f"the pad had moved {off:.3f} m before the first control tick"
    assert (ticks["v_t_x"][0] ** 2 + ticks["v_t_y"][0] ** 2) ** 0.5 < 0.1
    # the report overlays the stub PX4's own log
    assert (log_dir / "report" / "px4_overlay.png").exists()
    # a changed detector (focal length 2 % off) places the pad elsewhere: other commands
    other = replay(log_dir, ["camera.camera.fx_px=510"])
    assert other.redetect_mode == "exact" and other.max_setpoint_diff > 1e-3


def test_that_every_estimator_and_compensator_is_offered_by_the_cli():
    import argparse
    import typing

    from aaal_flight.commands import dry_run as cmd
    from aaal_flight.core.config import CompensatorConfig, EstimatorConfig

    p = argparse.ArgumentParser()
    cmd.register(p.add_subparsers())
    for cls, flag in ((EstimatorConfig, "--estimator"), (CompensatorConfig, "--compensator")):
        for kind in typing.get_args(typing.get_type_hints(cls)["kind"]):
            args = p.parse_args(["dry-run", flag, kind])
            assert getattr(args, flag[2:]) == kind


@pytest.mark.parametrize("omega", [1.0, 1.5, 2.0])
def test_that_the_carrier_flies_in_the_followers_arena_and_its_plan_fits(omega):
    """One fence for both vehicles; with the carrier's own ±3 m box, the 2 rad/s camera
    circle's predicted stop left the margin and the carrier aborted mid-landing."""
    opts = DryRunOptions(source="camera", omega_rad_s=omega)
    cfg = flight_config(opts, app_port=1, zenoh_port=2)
    carrier = carrier_flight_config(cfg)
    assert carrier.fence == cfg.safety.fence
    assert validate_trajectory(carrier_config(opts), carrier, opts.timeout_s) == []


def test_that_an_unlanded_flight_names_the_carriers_abort_as_its_cause():
    lost = "abort: pose measurements lost, landing marker not seen"
    aborted = {"outcome": "aborted", "reason": "geofence conflict at (-1.62, 0.92, 1.01) m"}
    assert reason_with_carrier(lost, False, aborted) == (
        f"{lost} (after the carrier's flight aborted: geofence conflict at (-1.62, 0.92, 1.01) m)")
    assert reason_with_carrier(lost, False, {"outcome": "landed"}) == lost
    assert reason_with_carrier("landed", True, aborted) == "landed"  # after the touchdown
