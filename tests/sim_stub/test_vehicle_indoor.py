"""The indoor PX4 (the stub's default): no GNSS, a position only from the external vision it
receives, PX4's arming checks, origin/home and position-loss failsafe. Real MAVSDK over UDP
loopback; the mocap is the only mock (the stub's true pose, sent as the EV a bridge sends)."""

from __future__ import annotations

import asyncio
import contextlib
import time

import numpy as np
import pytest
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from aaal_flight.edges.external_vision import (
    ExternalVisionConfig,
    direct_odometry_sender,
    odometry_from_pose,
    to_mavsdk,
)
from mocap.streams.schema import PoseMessage
from sim_stub.params import ParamStore
from sim_stub.px4_estimator import Ekf2Position, GeoOrigin
from sim_stub.px4_modes import FlightMode
from sim_stub.px4_vehicle import CmdResult, Px4Vehicle
from sim_stub.quadrotor import Ground
from tests.sim_stub.conftest import ARENA_EKF2_PARAMS, first, mavsdk_system, wait_for

ORIGIN = GeoOrigin(52.0, 4.37, 0.0)


# ------------------------------------------------------------------ pure (fake clock)
def _nav(**params) -> Ekf2Position:
    return Ekf2Position(ParamStore(overrides={**ARENA_EKF2_PARAMS, **params}))


def test_that_without_ev_an_indoor_ekf_has_no_local_or_global_position():
    nav = _nav()
    for k in range(200):
        nav.step(k * 0.01, np.zeros(3), np.zeros(3), armed=False)
    assert not nav.local_valid(2.0) and not nav.global_valid(2.0) and nav.home is None


def test_that_ev_is_ignored_unless_ekf2_ev_ctrl_uses_it():
    nav = _nav(EKF2_EV_CTRL=0)
    for k in range(100):
        t = k * 0.025
        nav.step(t, np.zeros(3), np.zeros(3), armed=False)
        nav.ev_sample(t, np.zeros(3))
    assert not nav.local_valid(2.5) and nav.ev_ignored == 100


def test_that_ev_makes_the_local_position_valid_and_the_estimate_is_the_ev_not_the_truth():
    nav = _nav()
    offset = np.array([0.2, -0.1, 0.05])  # a mocap frame 20 cm off the truth
    for k in range(100):
        t = k * 0.025
        nav.step(t, np.zeros(3), np.zeros(3), armed=False)
        nav.ev_sample(t, offset)
    assert nav.local_valid(2.5)
    np.testing.assert_allclose(nav.p_enu_m, offset, atol=1e-3)


def test_that_a_lag_longer_than_ekf2_ev_delay_is_fused_as_a_position_error_while_moving():
    def run(delay_ms: float) -> float:
        nav = _nav(EKF2_EV_DELAY=delay_ms)
        v = np.array([1.0, 0.0, 0.0])
        for k in range(400):  # 1 m/s east; the EV arrives 100 ms after its capture
            t = k * 0.005
            nav.step(t, v * t, v, armed=False)
            if k % 5 == 0 and t >= 0.1:
                nav.ev_sample(t, v * (t - 0.1))
        return float(abs(nav.p_enu_m[0] - 2.0 + 0.005))
    assert run(0.0) > 0.08          # treated as current: ~10 cm behind
    assert run(100.0) < 0.01        # EKF2_EV_DELAY says 100 ms: placed where it belongs


def test_that_the_local_position_is_lost_ekf2_noaid_tout_after_ev_stops():
    nav = _nav(EKF2_NOAID_TOUT=2_000_000)
    t = 0.0
    for k in range(40):
        t = k * 0.025
        nav.step(t, np.zeros(3), np.zeros(3), armed=True)
        nav.ev_sample(t, np.zeros(3))
    t_stop = t
    while nav.local_valid(t):
        t += 0.01
        nav.step(t, np.zeros(3), np.zeros(3), armed=True)
    assert t - t_stop == pytest.approx(2.0, abs=0.02)
    assert np.linalg.norm(nav.p_enu_m[:2]) > 0.05  # it dead-reckoned: the estimate drifted


def test_that_global_position_and_home_need_an_origin_and_a_local_position():
    nav = _nav(EKF2_EV_DELAY=0.0)
    assert nav.set_origin(0.0, ORIGIN) == (True, "")
    nav.step(0.0, np.zeros(3), np.zeros(3), armed=False)
    assert not nav.global_valid(0.0) and nav.home is None  # origin, but no local position yet
    nav.ev_sample(0.0, np.array([1.0, 2.0, 0.0]))
    nav.step(0.01, np.zeros(3), np.zeros(3), armed=False)
    assert nav.global_valid(0.01) and nav.home is not None
    np.testing.assert_allclose(nav.home.p_enu_m, [1.0, 2.0, 0.0], atol=1e-6)


def test_that_a_gps_vehicle_refuses_an_origin():
    nav = Ekf2Position(ParamStore(), gps=True, gps_origin=ORIGIN)
    assert nav.set_origin(0.0, GeoOrigin(0.0, 0.0, 0.0))[0] is False


def _vehicle_with_ev(origin: bool) -> tuple[Px4Vehicle, list[float]]:
    v = Px4Vehicle(params=ParamStore(overrides=ARENA_EKF2_PARAMS))
    clock = [0.0]
    if origin:
        v.set_gps_global_origin(0.0, ORIGIN)
    return v, clock


def _step(v: Px4Vehicle, clock: list[float], seconds: float, ev: bool = True) -> None:
    for _ in range(int(round(seconds / 0.005))):
        clock[0] += 0.005
        if ev and round(clock[0] / 0.005) % 5 == 0:
            v.ev_sample(clock[0], v.state.p_enu_m.copy())
        v.step(clock[0], 0.005, Ground(0.0))


def test_that_arming_is_refused_without_ev_with_px4s_preflight_message():
    v = Px4Vehicle(params=ParamStore(overrides=ARENA_EKF2_PARAMS))
    res, why = v.arm(0.0)
    assert res is CmdResult.DENIED and "No valid local position estimate" in why
    assert (3, "Preflight Fail: No valid local position estimate") in v.statustexts


def test_that_hold_needs_the_global_position_so_arming_waits_for_the_origin():
    v, clock = _vehicle_with_ev(origin=False)
    _step(v, clock, 0.5)
    res, why = v.arm(clock[0])
    assert res is CmdResult.DENIED and "No valid global position estimate" in why
    v.set_gps_global_origin(clock[0], ORIGIN)
    _step(v, clock, 0.1)
    assert v.arm(clock[0])[0] is CmdResult.ACCEPTED


def test_that_ev_lost_in_hold_falls_back_to_descend_and_lands():
    v, clock = _vehicle_with_ev(origin=True)
    _step(v, clock, 0.5)
    assert v.arm(clock[0])[0] is CmdResult.ACCEPTED
    assert v.takeoff(clock[0])[0] is CmdResult.ACCEPTED
    _step(v, clock, 5.0)
    assert v.mode is FlightMode.HOLD and not v.landed
    t_stop = clock[0]
    _step(v, clock, 5.5, ev=False)  # EKF2_NOAID_TOUT (5 s) later: no position
    fs = [e for e in v.events if e.kind == "failsafe"]
    assert fs and "No valid local position estimate" in fs[0].detail
    assert fs[0].t_s - t_stop == pytest.approx(5.0, abs=0.05)
    assert v.mode is FlightMode.DESCEND
    _step(v, clock, 6.0, ev=False)
    assert v.landed and v.crashed is None


# ------------------------------------------------------------------ over MAVLink, with MAVSDK
async def _feed_ev(system, vehicle, stop: asyncio.Event, *, direct: bool = True,
                   rate_hz: float = 40.0) -> None:
    """A bridge's stand-in: the stub's true pose (the mocap) sent as ODOMETRY at ``rate_hz``."""
    from mavsdk.asyncio.plugins.mocap import MocapAsync
    cfg = ExternalVisionConfig(enabled=True)
    send = (direct_odometry_sender(system, vehicle.cfg.system_id) if direct
            else MocapAsync(system).set_odometry)
    seq = 0
    while not stop.is_set():
        st = vehicle.sim.state
        o = odometry_from_pose(PoseMessage("follower", time.monotonic(),
                                           tuple(st.p_enu_m), tuple(st.q_wxyz), seq=seq), cfg)
        await send(o if direct else to_mavsdk(o))
        seq += 1
        await asyncio.sleep(1.0 / rate_hz)


@contextlib.asynccontextmanager
async def _ev_running(system, vehicle, **kw):
    stop = asyncio.Event()
    task = asyncio.create_task(_feed_ev(system, vehicle, stop, **kw))
    try:
        yield stop
    finally:
        stop.set()
        with contextlib.suppress(Exception):
            await asyncio.wait_for(task, 2.0)


async def test_that_an_indoor_stub_without_ev_sends_no_position_and_refuses_to_arm(indoor_stub):
    v = indoor_stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        tel = TelemetryAsync(system)
        texts: list[str] = []

        async def collect():
            async for s in tel.subscribe_status_text():
                texts.append(s.text)
        task = asyncio.create_task(collect())
        await asyncio.sleep(2.5)  # several SYS_STATUS, HOME_POSITION periods
        health = await first(tel.subscribe_health(), 5.0)
        assert not health.is_global_position_ok and not health.is_home_position_ok
        assert not health.is_armable
        assert not await first(tel.subscribe_health_all_ok(), 5.0, lambda ok: True)
        assert v.sent["LOCAL_POSITION_NED"] == 0 and v.sent["GLOBAL_POSITION_INT"] == 0
        assert v.sent["HOME_POSITION"] == 0
        with pytest.raises(ActionError):
            await ActionAsync(system).arm()
        await wait_for(lambda: any("Preflight Fail: No valid local position estimate" in t
                                   for t in texts), 3.0, "the pre-arm STATUSTEXT")
        task.cancel()
        assert not v.sim.armed


async def test_that_ev_odometry_gives_a_local_position_and_the_origin_a_home(indoor_stub):
    v = indoor_stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        tel = TelemetryAsync(system)
        async with _ev_running(system, v):
            pv = await first(tel.subscribe_position_velocity_ned(), 5.0)
            np.testing.assert_allclose([pv.position.north_m, pv.position.east_m],
                                       [v.sim.state.p_enu_m[1], v.sim.state.p_enu_m[0]],
                                       atol=0.01)
            assert v.sim.nav.ev_fused > 0
            with pytest.raises(ActionError):  # Hold needs a global position: no origin yet
                await ActionAsync(system).arm()
            from aaal_flight.edges.vehicle_link import set_gps_global_origin
            await set_gps_global_origin(system, v.cfg.system_id, ORIGIN.lat_deg, ORIGIN.lon_deg,
                                        ORIGIN.alt_m)
            home = await first(tel.subscribe_home(), 5.0)
            assert home.latitude_deg == pytest.approx(ORIGIN.lat_deg, abs=1e-5)
            await first(tel.subscribe_health(), 5.0, lambda h: h.is_armable)
            await ActionAsync(system).arm()
            assert v.sim.armed


async def test_that_odometry_in_the_mocap_frame_is_not_fused(indoor_stub):
    """MAVSDK's Mocap plugin sends MOCAP_NED: PX4's receiver drops that frame."""
    v = indoor_stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system, _ev_running(system, v, direct=False):
        await wait_for(lambda: v.recorder.counts["ODOMETRY"] > 20, 5.0, "ODOMETRY")
        assert v.sim.nav.ev_fused == 0 and v.recorder.counts["EV_FRAME_UNSUPPORTED"] > 20
        assert v.sent["LOCAL_POSITION_NED"] == 0


async def test_that_ev_stopping_in_flight_ends_in_px4s_descend_and_a_landing(indoor_stub):
    v = indoor_stub.vehicles[0]
    v.params.set("EKF2_NOAID_TOUT", 1_000_000)
    async with mavsdk_system(v.mavsdk_url) as system:
        action = ActionAsync(system)
        async with _ev_running(system, v) as stop:
            from aaal_flight.edges.vehicle_link import set_gps_global_origin
            await set_gps_global_origin(system, 1, ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m)
            await first(TelemetryAsync(system).subscribe_health(), 5.0, lambda h: h.is_armable)
            await action.arm()
            await action.takeoff()
            await wait_for(lambda: v.sim.mode is FlightMode.HOLD and v.sim.state.p_enu_m[2] > 1.2,
                           15.0, "take-off to hold")
            stop.set()  # the bridge dies
        await wait_for(lambda: v.sim.mode is FlightMode.DESCEND, 5.0, "PX4's Descend")
        mode = await first(TelemetryAsync(system).subscribe_flight_mode(), 3.0,
                           lambda m: m.name == "LAND")
        assert mode.name == "LAND"  # PX4 shows Descend as AUTO LAND
        await wait_for(lambda: v.sim.landed and not v.sim.armed, 20.0, "landed and disarmed")
        assert v.sim.crashed is None
