"""``aaal preflight``: the checklist against an indoor stub PX4 fed by a real ``aaal ev-bridge``,
and bad input (a wrong config, an unreachable vehicle, a missing mocap body): which check failed,
a non-zero exit, nothing armed."""

from __future__ import annotations

import asyncio
import json
import sys

import pytest

from aaal_flight.harness.dry_run import BridgeProcess, bridge_overrides
from mocap.base.ports import free_udp_port
from tests.aaal_flight.follower.stub_world import in_process_world
from tests.sim_stub.conftest import ARENA_EKF2_PARAMS

INDOOR = ("external_vision.enabled=true", "external_vision.forwarder=bridge")


async def _preflight(*sets: str) -> tuple[int, str, str]:
    args = [a for s in sets for a in ("--set", s)]
    p = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "aaal_flight", "preflight", "configs/dry_run.toml", *args,
        "--json", stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    out, err = await asyncio.wait_for(p.communicate(), 120)
    return p.returncode, out.decode(), err.decode()


def _zenoh(cfg) -> str:
    return f"mocap.zenoh.connect={list(cfg.mocap.zenoh.connect)!r}".replace("'", '"')


def _checks(out: str) -> dict[str, dict]:
    return {c["name"]: c for c in json.loads(out.strip().splitlines()[-1])["checks"]}


@pytest.mark.slow
async def test_that_preflight_passes_on_an_indoor_px4_fed_by_the_bridge_and_names_failures():
    app_port = free_udp_port()
    url = f"vehicle.url=udpin://127.0.0.1:{app_port}"
    async with in_process_world(*INDOOR, url, gps=False, params=ARENA_EKF2_PARAMS) as (cfg, f):
        zport = int(cfg.mocap.zenoh.connect[0].rsplit(":", 1)[1])
        bridge = BridgeProcess("configs/dry_run.toml",
                               bridge_overrides("follower", f.cfg.gcs_port, app_port, zport),
                               120.0)
        await bridge.start()
        try:
            rc, out, err = await _preflight(*INDOOR, url, _zenoh(cfg))
            checks = _checks(out)
            assert rc == 0, [c for c in checks.values() if not c["ok"]]
            assert checks["external vision"]["ok"] and checks["home"]["ok"]
            assert checks["param EKF2_EV_CTRL"]["found"] == "15"
            # a missing mocap body: that check fails, the exit is non-zero
            rc, out, _ = await _preflight(*INDOOR, url, _zenoh(cfg),
                                          "mocap.carrier_body=nobody")
            checks = _checks(out)
            assert rc == 1 and not checks["carrier tracked"]["ok"]
            assert checks["carrier tracked"]["found"] == "no pose"
            # EKF2 not set up for EV: the parameter check says what it found and wants
            f.params.set("EKF2_HGT_REF", 1)
            rc, out, _ = await _preflight(*INDOOR, url, _zenoh(cfg))
            c = _checks(out)["param EKF2_HGT_REF"]
            assert rc == 1 and not c["ok"] and c["found"] == "1" and "3" in c["wanted"]
        finally:
            await bridge.stop()
        assert not f.sim.armed and not [e for e in f.sim.events if e.kind == "armed"]


async def test_that_preflight_without_the_bridge_fails_the_ev_check(tmp_path):
    async with in_process_world(*INDOOR, gps=False, params=ARENA_EKF2_PARAMS) as (cfg, f):
        rc, out, _ = await _preflight(*INDOOR, f"vehicle.url={cfg.vehicle.url}", _zenoh(cfg))
        checks = _checks(out)
        assert rc == 1 and not checks["external vision"]["ok"]
        assert "ev-bridge" in checks["external vision"]["reason"]
        assert not checks["position vs mocap"]["ok"] and not checks["PX4 pre-arm"]["ok"]
        assert not f.sim.armed


async def test_that_preflight_against_an_unreachable_vehicle_fails_the_link_check():
    rc, out, _ = await _preflight(f"vehicle.url=udpin://127.0.0.1:{free_udp_port()}",
                                  "vehicle.connect_timeout_s=1")
    checks = _checks(out)
    assert rc == 1 and not checks["link"]["ok"] and "no PX4 autopilot" in checks["link"]["reason"]


async def test_that_preflight_refuses_a_wrong_config_naming_the_key():
    rc, out, err = await _preflight("vehicle.no_such_key=1")
    assert rc == 2 and "no_such_key" in err and out == ""


@pytest.mark.parametrize("cmd", ["preflight", "ev-bridge"])
def test_that_the_arena_commands_have_help(cmd, capsys):
    from aaal_flight.cli import main
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--help"])
    assert exc.value.code == 0 and "usage" in capsys.readouterr().out


def test_that_ev_bridge_refuses_a_config_without_external_vision(capsys):
    from aaal_flight.cli import main
    assert main(["ev-bridge", "configs/dry_run.toml", "--set",
                 "external_vision.enabled=false"]) == 2
    assert "enabled = false" in capsys.readouterr().err


async def test_that_restore_writes_back_the_parameters_a_flight_changed(tmp_path):
    from aaal_flight.log.writer import FlightLog
    from sim_stub.world import running_stub
    log = FlightLog(tmp_path / "flight", meta={})
    log.event("params", 0.0, text="PX4 parameters set",
              params={"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 4.0},
              before={"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0})
    log.close()
    async with running_stub(vehicles=1, gps=True,
                            params={"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 4}) as world:
        v = world.vehicles[0]
        p = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "aaal_flight", "preflight", "configs/dry_run.toml", "--set",
            f"vehicle.url={v.mavsdk_url}", "--restore", str(tmp_path / "flight"), "--json",
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
        out, err = await asyncio.wait_for(p.communicate(), 60)
        assert p.returncode == 0, err.decode()[-2000:]
        assert json.loads(out)["restored"] == {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0}
        assert v.params.get("COM_OF_LOSS_T") == 1.0 and v.params.get("COM_OBL_RC_ACT") == 0
        assert not v.sim.armed


async def test_that_restore_refuses_a_log_without_the_values_before(tmp_path):
    (tmp_path / "events.jsonl").write_text("")
    rc, out, err = await _preflight_restore(str(tmp_path))
    assert rc == 1 and "no 'params' event" in err


async def _preflight_restore(log: str) -> tuple[int, str, str]:
    p = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "aaal_flight", "preflight", "configs/dry_run.toml", "--set",
        f"vehicle.url=udpin://127.0.0.1:{free_udp_port()}", "--restore", log,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    out, err = await asyncio.wait_for(p.communicate(), 60)
    return p.returncode, out.decode(), err.decode()
