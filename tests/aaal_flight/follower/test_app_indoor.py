"""The flight app on an indoor PX4 (the stub's default: no GNSS, position only from external
vision): it refuses to fly without EV flowing, and with ``aaal ev-bridge`` as its own process a
SIGKILLed app leaves PX4 with a position, so PX4's own offboard-loss failsafe lands it."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys

import pytest

from aaal_flight.follower.app import FlightApp
from aaal_flight.harness.dry_run import BridgeProcess, bridge_overrides
from mocap.base.ports import free_udp_port
from sim_stub.px4_modes import FlightMode
from tests.aaal_flight.follower.stub_world import in_process_world
from tests.sim_stub.conftest import ARENA_EKF2_PARAMS, wait_for

INDOOR = ("external_vision.enabled=true", "external_vision.forwarder=bridge")


async def test_that_the_app_refuses_to_fly_an_indoor_px4_without_external_vision(tmp_path):
    async with in_process_world(*INDOOR, gps=False, params=ARENA_EKF2_PARAMS) as (cfg, f):
        result = await FlightApp(cfg, log_dir=tmp_path).run()
        assert not result.landed and result.ticks == 0
        assert "refusing to fly" in result.reason and "external vision at 0.0 Hz" in result.reason
        assert "ev-bridge" in result.reason
        assert not f.sim.armed and not [e for e in f.sim.events if e.kind == "armed"]


def _zenoh_port(cfg) -> int:
    return int(cfg.mocap.zenoh.connect[0].rsplit(":", 1)[1])


@pytest.mark.slow
async def test_that_a_sigkilled_app_leaves_the_bridge_feeding_and_px4_holds_on_its_position(
        tmp_path):
    app_port = free_udp_port()
    async with in_process_world(*INDOOR, f"vehicle.url=udpin://127.0.0.1:{app_port}",
                                gps=False, params=ARENA_EKF2_PARAMS) as (cfg, f):
        bridge = BridgeProcess("configs/dry_run.toml",
                               bridge_overrides("follower", f.cfg.gcs_port, app_port,
                                                _zenoh_port(cfg)), 300.0)
        await bridge.start()
        app = None
        try:
            sets = [a for o in (*INDOOR, f"vehicle.url=udpin://127.0.0.1:{app_port}",
                                f"mocap.zenoh.connect={list(cfg.mocap.zenoh.connect)!r}"
                                .replace("'", '"'), "vehicle.takeoff_altitude_m=1.2",
                                f"log.dir={tmp_path}", "log.report=false")
                    for a in ("--set", o)]
            app = subprocess.Popen([sys.executable, "-m", "aaal_flight", "fly",
                                    "configs/dry_run.toml", *sets],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                   start_new_session=True)
            await wait_for(lambda: f.sim.mode is FlightMode.OFFBOARD, 90.0, "the app in offboard")
            os.killpg(app.pid, signal.SIGKILL)  # the app dies mid-landing
            app.wait(10)
            n_ev = f.sim.nav.ev_fused
            # COM_OBL_RC_ACT = 5 (configs/dry_run.toml): PX4 holds — in Hold, which needs the
            # position the bridge still gives it and the origin it set (without them, PX4
            # would fall back to Land, then to a blind Descend)
            await wait_for(lambda: f.sim.mode is FlightMode.HOLD, 5.0, "PX4's Hold")
            await wait_for(lambda: f.sim.nav.ev_fused > n_ev + 40, 20.0,
                           "EV still fused after the app died")
            assert f.sim.mode is FlightMode.HOLD and not f.sim.landed and f.sim.armed
            assert not [e for e in f.sim.events if e.kind == "failsafe"]  # never lost position
            assert not [e for e in f.sim.events if e.kind == "mode" and
                        e.detail.startswith(("DESCEND", "LAND"))]
            assert f.sim.crashed is None
            assert bridge.proc.poll() is None  # the bridge outlived the app
        finally:
            if app is not None and app.poll() is None:
                os.killpg(app.pid, signal.SIGKILL)
            await bridge.stop()
        await asyncio.sleep(0)
