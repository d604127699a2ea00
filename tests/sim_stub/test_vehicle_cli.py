"""``python -m sim_stub``: help, a bounded run reporting JSON, and the latency measurement."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mocap.base.ports import free_udp_port
from sim_stub.__main__ import main
from sim_stub.latency import measure_set_attitude_latency


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["latency", "--help"]])
def test_that_every_command_has_help(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    assert "usage: aaal-stub" in capsys.readouterr().out


def test_that_a_bounded_run_reports_its_vehicles_as_json():
    port = free_udp_port()
    out = subprocess.run(
        [sys.executable, "-m", "sim_stub", "--vehicles", "2", "--base-port", str(port),
         "--duration", "1", "--zenoh", "off", "--json", "--param", "COM_OF_LOSS_T=0.5"],
        capture_output=True, text=True, timeout=30, check=True).stdout.splitlines()
    started, final = json.loads(out[0])["started"], json.loads(out[-1])
    assert [(v["name"], v["system_id"]) for v in started] == [("follower", 1), ("carrier", 2)]
    assert started[1]["sends_to"].endswith(str(port + 1))
    assert [v["mode"] for v in final["vehicles"]] == ["HOLD", "HOLD"]


def test_that_a_bad_param_override_is_refused():
    with pytest.raises(SystemExit) as exc:
        main(["run", "--param", "COM_OF_LOSS_T"])
    assert exc.value.code == 2


async def test_that_the_latency_measurement_matches_every_setpoint():
    res = await measure_set_attitude_latency(count=40, rate_hz=100.0)
    assert res.matched == res.sent == 40
    assert 0.0 < res.median_ms <= res.p99_ms <= res.max_ms


def _write(tmp_path, text: str):
    path = tmp_path / "stub.toml"
    path.write_text(text)
    return path


def test_that_a_stub_config_file_sets_vehicles_and_streams(tmp_path):
    from sim_stub.stub_config import load_stub_config
    path = _write(tmp_path, """
physics_hz = 250.0
[[vehicles]]
name = "follower"
gcs_port = 15000
param_overrides = [["COM_OF_LOSS_T", 0.5]]
[[vehicles]]
name = "carrier"
system_id = 2
gcs_port = 15001
quad = { mass_kg = 2.0 }
[mocap]
latency_s = 0.02
""")
    cfg = load_stub_config(path, ["mocap.rate_hz=60"])
    assert [v.name for v in cfg.vehicles] == ["follower", "carrier"]
    assert cfg.vehicles[1].quad.mass_kg == 2.0
    assert dict(cfg.vehicles[0].param_overrides) == {"COM_OF_LOSS_T": 0.5}
    assert (cfg.mocap.latency_s, cfg.mocap.rate_hz, cfg.physics_hz) == (0.02, 60.0, 250.0)


@pytest.mark.parametrize("text, key", [
    ("[[vehicles]]\nname = 'f'\nsystem_id = 0\n", "vehicles[0].system_id"),
    ("[[vehicles]]\nname = 'f'\nspeed = 3\n", "vehicles[0].speed"),
    ("[[vehicles]]\nname = 'f'\nparam_overrides = [['NOPE', 1.0]]\n", "NOPE"),
    ("[mocap]\ndropout_prob = 2.0\n", "mocap.dropout_prob"),
    ("[[vehicles]]\nname = 'a'\n[[vehicles]]\nname = 'a'\nsystem_id = 2\n", "unique"),
])
def test_that_a_bad_stub_config_is_refused_naming_the_key(tmp_path, text, key, capsys):
    path = _write(tmp_path, text)
    assert main(["run", "--config", str(path), "--zenoh", "off", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and key in err
