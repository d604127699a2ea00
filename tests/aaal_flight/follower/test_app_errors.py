"""Bad input stops the flight with a clear message and a non-zero exit, before anything arms."""

import subprocess
import sys

import pytest

from aaal_flight.follower.app import FlightApp
from aaal_flight.follower.config import load_flight_config
from mocap.base.ports import free_udp_port
from mocap.base.tomlconf import ConfigError
from sim_stub.world import running_stub

DRY = "configs/dry_run.toml"


def _fly(config_path, *overrides, timeout=60):
    args = [sys.executable, "-m", "aaal_flight", "fly", str(config_path)]
    for o in overrides:
        args += ["--set", o]
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("text, expected", [
    ("source = = 'mocap'\n", "not valid TOML"),
    ("source = 'radar'\n", "source: 'radar' is not allowed, expected one of 'mocap', 'camera'"),
    ("[controller.logic]\nr_m_m = -0.3\n", "controller.logic.r_m_m: -0.3 is out of range"),
    ("[vehicle]\nurll = 'udpin://127.0.0.1:1'\n", "vehicle.urll: unknown key"),
])
def test_that_a_bad_config_names_file_key_and_expectation(tmp_path, text, expected):
    cfg = tmp_path / "flight.toml"
    cfg.write_text(text)
    out = _fly(cfg)
    assert out.returncode == 2
    assert str(cfg) in out.stderr and expected in out.stderr


def test_that_an_unreachable_vehicle_is_named_and_exits_non_zero(tmp_path):
    port = free_udp_port()
    out = _fly(DRY, f"vehicle.url=udpin://127.0.0.1:{port}", "vehicle.connect_timeout_s=1.0",
               f"log.dir={tmp_path}")
    assert out.returncode == 1
    assert f"no PX4 autopilot answered on 'udpin://127.0.0.1:{port}'" in out.stderr


def test_that_a_missing_calibration_file_is_refused_at_start(tmp_path):
    cfg = load_flight_config(DRY, ["source=camera", f"camera.calibration_file={tmp_path}/x.yaml"])
    with pytest.raises(ConfigError, match="x.yaml: <top level>: calibration file not found"):
        FlightApp(cfg, log_dir=tmp_path)


@pytest.mark.parametrize("overrides, message", [
    (["source=camera", "camera.frames=device", "camera.capture.device=/dev/video-none"],
     "camera: cannot open v4l2 device '/dev/video-none'"),
    (["source=mocap", "mocap.wait_publisher_s=1.0", "mocap.zenoh.connect=[]",
      "mocap.zenoh.listen=[\"tcp/127.0.0.1:0\"]"],
     "mocap: no pose of 'pad' on aaal/mocap/pad/pose within 1 s"),
])
async def test_that_a_missing_pose_source_stops_before_arming(tmp_path, overrides, message):
    async with running_stub(vehicles=1, gps=True) as world:
        stub = world.vehicles[0]
        # a GPS stub: PX4's position is not the mocap, no ev-bridge
        cfg = load_flight_config(DRY, [f"vehicle.url={stub.mavsdk_url}",
                                       "external_vision.enabled=false", *overrides])
        result = await FlightApp(cfg, log_dir=tmp_path).run()
        assert not result.landed and message in result.reason
        assert not stub.sim.armed
        assert not any(c.fields["command"] == 400 for c in stub.recorder.commands)  # no ARM
