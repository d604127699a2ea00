"""The flight app against an in-process stub world (its recorder readable): a landing on the
carrier standing on the floor, with the follower's mocap pose forwarded to PX4 as ODOMETRY."""

import warnings

import numpy as np
import pytest

from aaal_flight.follower.app import FlightApp
from aaal_flight.harness import machine_load
from sim_stub.px4_modes import FlightMode
from tests.aaal_flight.follower.stub_world import in_process_world
from tests.sim_stub.conftest import ARENA_EKF2_PARAMS


@pytest.mark.slow
async def test_that_the_app_lands_and_forwards_external_vision_to_px4(tmp_path):
    # an indoor PX4: its only position is the ODOMETRY the app's own forwarder sends
    meter = machine_load.start()
    async with in_process_world("external_vision.enabled=true", "external_vision.forwarder=app",
                                gps=False, params=ARENA_EKF2_PARAMS) as (cfg, follower):
        app = FlightApp(cfg, log_dir=tmp_path)
        result = await app.run()
        mode, armed = follower.sim.mode, follower.sim.armed
    load = meter.stop() if meter is not None else None
    assert not follower.sim.crashed
    # the forwarding holds at any speed of the machine
    odo = [r for r in follower.recorder.vision if r.kind == "ODOMETRY"]
    assert len(odo) > 20
    t = np.array([r.t_mono_s for r in odo])
    rate = (len(t) - 1) / (t[-1] - t[0])
    # the forwarder's absolute 40 Hz schedule never bursts above it; the floor is a sanity
    # check only (a loaded shared machine is slower: rates are measured in bench/, not here)
    assert 10.0 <= rate <= 42.0
    assert app.external_vision.counters.errors == 0
    assert follower.sim.nav.ev_fused > 20 and follower.sim.home_enu_m is not None
    if not result.landed and load is not None and load.loaded:
        # Others took the CPU: the stub and the app share this process and fall behind real
        # time, and the loop watchdog holds PX4 when a tick comes 0.25 s late (seen under
        # scripts/suite_under_load.py: a 0.29 s gap at q = 2). The landing is then no verdict
        # on the app (docs/testing.md); a safe end is: our own hold or abort, or PX4's
        # offboard-loss failsafe, with PX4 landing or holding or disarmed, and no crash.
        assert (result.supervisor_actions.get("WATCHDOG_HOLD")
                or result.reason.startswith(("abort:", "PX4 left offboard"))), result.reason
        assert mode in (FlightMode.LAND, FlightMode.HOLD) or not armed, mode
        warnings.warn(f"in-process landing on a loaded machine ({load.foreign_cores:.2f} cores "
                      f"taken by others): not landed ({result.reason}), landing not required",
                      stacklevel=1)
        return
    assert result.landed, result.reason
    # on the carrier's pad (the carrier stands on the floor 1.5 m east of the follower)
    assert np.hypot(*(follower.sim.state.p_enu_m[:2] - np.array([1.5, 0.0]))) < 0.15
