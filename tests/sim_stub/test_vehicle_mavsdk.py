"""The stub vehicle flown by the real MAVSDK 4.1 binding over UDP loopback."""

from __future__ import annotations

import asyncio
import math
import socket
import time

import numpy as np
import pytest
from mavsdk.asyncio import Autopilot, Vehicle
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.mocap import (
    AngleBody,
    Covariance,
    MocapAsync,
    PositionBody,
    VisionPositionEstimate,
)
from mavsdk.asyncio.plugins.offboard import (
    Attitude,
    OffboardAsync,
    OffboardError,
    PositionNedYaw,
)
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

from mocap.base.frames import quat_enu_flu_to_ned_frd
from sim_stub.px4_modes import FlightMode as StubMode
from tests.sim_stub.conftest import first, mavsdk_system, wait_for


async def _healthy(tel: TelemetryAsync) -> None:
    await first(tel.subscribe_health_all_ok(), 10.0, bool)


async def _airborne(system, vehicle) -> tuple[ActionAsync, TelemetryAsync]:
    tel, act = TelemetryAsync(system), ActionAsync(system)
    await _healthy(tel)
    await act.arm()
    await act.takeoff()
    await wait_for(lambda: vehicle.sim.mode is StubMode.HOLD and not vehicle.sim.landed,
                   10.0, "takeoff to hold")
    return act, tel


async def test_that_mavsdk_connects_and_sees_a_healthy_px4_quadrotor(stub):
    v = stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        tel = TelemetryAsync(system)
        await _healthy(tel)
        assert await system.get_system_id() == 1
        health = await tel.health()
        assert health.is_global_position_ok and health.is_local_position_ok
        assert health.is_home_position_ok and health.is_armable
        assert (await system.autopilot_type()) == Autopilot.PX4
        assert (await system.vehicle_type()) == Vehicle.MULTICOPTER
        mode = await first(tel.subscribe_flight_mode(), 5.0)
        assert mode == FlightMode.HOLD
        # MAVSDK's start-up requests were all answered
        asked = {int(c.fields["params"][0]) for c in v.recorder.commands
                 if c.fields["command"] == 512}
        assert {148, 242} <= asked
        assert all(c.fields["result"] == "ACCEPTED" for c in v.recorder.commands)


async def test_that_a_sensor_fault_shows_in_mavsdk_health(stub):
    v = stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        tel = TelemetryAsync(system)
        await _healthy(tel)
        v.set_sensor_fault("gps")
        await first(tel.subscribe_health_all_ok(), 5.0, lambda ok: not ok)
        assert not (await tel.health()).is_global_position_ok
        act = ActionAsync(system)
        with pytest.raises(ActionError):
            await act.arm()  # pre-arm checks fail
        assert not v.sim.armed
        v.set_sensor_fault("gps", faulty=False)
        await first(tel.subscribe_health_all_ok(), 5.0, bool)
        await act.arm()
        assert v.sim.armed


async def test_that_telemetry_streams_arrive_at_their_rates(stub):
    v = stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        tel = TelemetryAsync(system)
        await _healthy(tel)

        async def count(agen, seconds: float) -> int:
            n = 0
            t_end = time.monotonic() + seconds
            async def loop():
                nonlocal n
                async for _ in agen:
                    n += 1
            with pytest.raises(asyncio.TimeoutError):
                await asyncio.wait_for(loop(), max(0.0, t_end - time.monotonic()))
            return n

        window = 2.0
        before, dropped_before = dict(v.sent), stub.dropped_s
        n_att, n_pos = await asyncio.gather(
            count(tel.subscribe_attitude_quaternion(), window),
            count(tel.subscribe_position_velocity_ned(), window))

        def check(n: int, name: str, rate_hz: float, sent_before: int, dropped_before: float,
                  upper: float = 1.2) -> None:
            """Never above the rate (load cannot raise it); what the stub sent arrives; and
            it sent at the rate over the time it ran (a stub starved past its step budget
            drops time, and skips the periods in it rather than burst them)."""
            sent = v.sent[name] - sent_before
            ran_s = window - (stub.dropped_s - dropped_before)
            assert n <= upper * rate_hz * window and sent <= upper * rate_hz * window, (n, sent)
            assert n >= 0.9 * sent and sent >= 0.6 * rate_hz * ran_s, (n, sent, ran_s)

        check(n_att, "ATTITUDE_QUATERNION", 50.0, before.get("ATTITUDE_QUATERNION", 0),
              dropped_before)
        check(n_pos, "LOCAL_POSITION_NED", 30.0, before.get("LOCAL_POSITION_NED", 0),
              dropped_before)
        await tel.set_rate_position_velocity_ned(10.0)
        await asyncio.sleep(0.2)  # the rate change has reached the stub
        pos_before, dropped_before = v.sent["LOCAL_POSITION_NED"], stub.dropped_s
        n_slow = await count(tel.subscribe_position_velocity_ned(), window)
        check(n_slow, "LOCAL_POSITION_NED", 10.0, pos_before, dropped_before, upper=1.3)
        assert v.rates_hz["LOCAL_POSITION_NED"] == pytest.approx(10.0)


async def test_that_a_full_attitude_flight_arms_takes_off_follows_holds_lands_disarms(stub):
    v = stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        act, tel = await _airborne(system, v)
        assert await tel.armed()
        assert await first(tel.subscribe_in_air(), 5.0, bool)
        off = OffboardAsync(system)
        roll_deg, yaw_deg = 10.0, 30.0
        await off.set_attitude(Attitude(roll_deg, 0.0, yaw_deg, 0.52))
        await asyncio.sleep(1.2)  # PX4 wants the stream for a second before offboard
        hb_before = v.sent["HEARTBEAT"]
        await off.start()
        # the heartbeat showing OFFBOARD went out with the ack, not at the next 1 Hz tick
        assert v.sent["HEARTBEAT"] > hb_before
        assert await first(tel.subscribe_flight_mode(), 3.0,
                           lambda m: m == FlightMode.OFFBOARD) == FlightMode.OFFBOARD
        # the follower's attitude follows the setpoint: compare in NED/FRD, as MAVSDK sees it.
        # Waited for, not slept for: a starved stub runs in slow motion (it drops simulated
        # time), so after 1 s of wall clock the yaw had once not settled (34.7° of 30°)
        await first(tel.subscribe_attitude_euler(), 15.0,
                    lambda e: abs(e.roll_deg - roll_deg) <= 1.0
                    and abs(e.yaw_deg - yaw_deg) <= 1.0)
        rec = v.recorder.attitude_targets[-1].fields
        assert rec["thrust_norm"] == pytest.approx(0.52)
        # the stub applied exactly the received setpoint (ENU/FLU of the NED/FRD quaternion)
        np.testing.assert_allclose(quat_enu_flu_to_ned_frd(rec["q_enu_flu_wxyz"]),
                                   np.sign(rec["q_ned_frd_wxyz"][0]) *
                                   np.array(rec["q_ned_frd_wxyz"]), atol=1e-6)
        # a second setpoint: the attitude follows it too
        await off.set_attitude(Attitude(-5.0, 8.0, -20.0, 0.55))
        # PX4's yaw is the slow axis (MC_YAW_P 2.8 on a yaw-weighted error, a yaw rate loop
        # behind a 2 Hz torque low-pass): a 50° turn takes a couple of seconds to settle
        await first(tel.subscribe_attitude_euler(), 15.0,
                    lambda e: abs(e.roll_deg + 5.0) <= 1.0 and abs(e.pitch_deg - 8.0) <= 1.0
                    and abs(e.yaw_deg + 20.0) <= 2.0)
        await off.set_attitude(Attitude(0.0, 0.0, yaw_deg, 0.5))
        await act.hold()
        assert await first(tel.subscribe_flight_mode(), 3.0,
                           lambda m: m == FlightMode.HOLD) == FlightMode.HOLD
        await act.land()
        await first(tel.subscribe_landed_state(), 15.0, lambda s: s == LandedState.ON_GROUND)
        await first(tel.subscribe_armed(), 5.0, lambda a: not a)  # auto-disarm
        assert v.sim.crashed is None
        kinds = [e.kind for e in v.sim.events]
        assert kinds.index("landed") < kinds.index("disarmed", kinds.index("landed"))


async def test_that_offboard_start_is_refused_without_a_setpoint_stream(stub):
    v = stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        await _airborne(system, v)
        off = OffboardAsync(system)
        # MAVSDK itself refuses start() before any setpoint: send the mode command raw
        # through the one setpoint it accepts, then start at once (no 1 s stream yet).
        await off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
        with pytest.raises(OffboardError):
            await off.start()
        assert v.sim.mode is StubMode.HOLD
        denied = [c for c in v.recorder.commands
                  if c.fields["command"] == 176 and c.fields["result"] == "DENIED"]
        assert denied


async def test_that_offboard_loss_fails_safe_after_com_of_loss_t(stub):
    v = stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        act, tel = await _airborne(system, v)
        param = ParamAsync(system)
        await param.set_param_int("COM_OBL_RC_ACT", 4)  # land
        await param.set_param_float("COM_OF_LOSS_T", 0.5)
        off = OffboardAsync(system)
        await off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
        await asyncio.sleep(1.2)
        await off.start()
        await wait_for(lambda: v.sim.mode is StubMode.OFFBOARD, 3.0, "offboard")
        await asyncio.sleep(0.5)
        assert v.sim.mode is StubMode.OFFBOARD  # MAVSDK's own 20 Hz resends keep it there
        off.destroy()  # the setpoint stream ends with no mode change asked for
        await wait_for(lambda: v.sim.mode is StubMode.LAND, 3.0, "land failsafe")
        loss = [e for e in v.sim.events if e.kind == "offboard_loss"]
        assert len(loss) == 1 and "LAND" in loss[0].detail
        # fired COM_OF_LOSS_T after the last setpoint, not at once and not late: late by a
        # physics step, or by the time a CPU-starved stub dropped (as a starved PX4 would be)
        last_sp = v.recorder.attitude_targets[-1].fields["t_s"]
        after = loss[0].t_s - last_sp
        assert 0.5 < after <= 0.5 + 2 * stub.physics_dt_s + stub.dropped_s + 1e-9, \
            (after, stub.dropped_s)
        assert await first(tel.subscribe_flight_mode(), 3.0,
                           lambda m: m == FlightMode.LAND) == FlightMode.LAND


async def test_that_position_setpoints_fly_the_carrier(stub_pair):
    c = stub_pair.vehicle("carrier")
    async with mavsdk_system(c.mavsdk_url) as system:
        await _airborne(system, c)
        off = OffboardAsync(system)
        target = PositionNedYaw(1.0, 2.5, -1.5, 90.0)  # 1 m north, 2.5 m east, 1.5 m up
        await off.set_position_ned(target)
        await asyncio.sleep(1.2)
        await off.start()
        p_goal = np.array([2.5, 1.0, 1.5])  # ENU
        await wait_for(lambda: np.linalg.norm(c.sim.state.p_enu_m - p_goal) < 0.1, 15.0,
                       "carrier at the position setpoint")
        rec = c.recorder.position_targets[-1].fields
        np.testing.assert_allclose(rec["p_enu_m"], p_goal, atol=1e-6)
        assert rec["yaw_enu_rad"] == pytest.approx(0.0, abs=1e-6)  # NED 90° = east = ENU 0
        await off.stop()


async def test_that_external_vision_poses_are_recorded(stub):
    v = stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        mocap = MocapAsync(system)
        for k in range(5):
            await mocap.set_vision_position_estimate(VisionPositionEstimate(
                time_usec=1000 + k, position_body=PositionBody(1.0, 2.0, -0.5 - k),
                angle_body=AngleBody(0.0, 0.0, 0.1),
                pose_covariance=Covariance([float("nan")])))
        await wait_for(lambda: len(v.recorder.vision) >= 5, 3.0, "vision poses")
        got = [r.fields for r in v.recorder.vision]
        assert [g["mavpackettype"] for g in got] == ["VISION_POSITION_ESTIMATE"] * 5
        assert [g["z"] for g in got] == pytest.approx([-0.5 - k for k in range(5)])


async def test_that_params_are_read_and_written(stub):
    v = stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        param = ParamAsync(system)
        assert await param.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
        assert await param.get_param_int("COM_OBL_RC_ACT") == 0
        assert await param.get_param_float("MPC_THR_HOVER") == pytest.approx(
            v.cfg.quad.hover_thrust_norm)
        await param.set_param_int("EKF2_EV_CTRL", 15)
        await param.set_param_float("COM_OF_LOSS_T", 0.7)
        assert v.params.get("EKF2_EV_CTRL") == 15
        assert v.params.get("COM_OF_LOSS_T") == pytest.approx(0.7)
        assert await param.get_param_int("EKF2_EV_CTRL") == 15
        all_params = await param.get_all_params()
        names = {p.name for p in all_params.float_params} | {p.name for p in
                                                             all_params.int_params}
        assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER", "EKF2_EV_CTRL"} <= names
        assert len(names) == len(v.params)


async def test_that_two_vehicles_fly_at_once(stub_pair):
    f, c = stub_pair.vehicle("follower"), stub_pair.vehicle("carrier")
    async with mavsdk_system(f.mavsdk_url) as sf, mavsdk_system(c.mavsdk_url) as sc:
        assert await sf.get_system_id() == 1
        assert await sc.get_system_id() == 2
        await asyncio.gather(_airborne(sf, f), _airborne(sc, c))
        pf, pc = (await first(TelemetryAsync(sf).subscribe_position_velocity_ned()),
                  await first(TelemetryAsync(sc).subscribe_position_velocity_ned()))
        assert pf.position.down_m == pytest.approx(-f.params.get("MIS_TAKEOFF_ALT"), abs=0.2)
        # the carrier starts 1.5 m east of the follower (NED east = ENU x)
        assert pc.position.east_m - pf.position.east_m == pytest.approx(1.5, abs=0.1)
        gf, gc = (await first(TelemetryAsync(sf).subscribe_position()),
                  await first(TelemetryAsync(sc).subscribe_position()))
        east_m = math.radians(gc.longitude_deg - gf.longitude_deg) * 6_378_137.0 * math.cos(
            math.radians(gf.latitude_deg))
        assert east_m == pytest.approx(1.5, abs=0.1)
        assert gf.relative_altitude_m == pytest.approx(-pf.position.down_m, abs=0.2)


async def test_that_garbage_on_its_port_does_not_disturb_a_flying_vehicle(stub):
    v = stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        act, tel = await _airborne(system, v)
        await asyncio.sleep(1.0)  # settle in hold
        p_before = v.sim.state.p_enu_m.copy()
        rng = np.random.default_rng(4)
        good = v.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(v.mav)
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        unknown_cmd = v.mav.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for i in range(300):
                s.sendto(rng.integers(0, 256, int(rng.integers(1, 300)),
                                      dtype=np.uint8).tobytes(), ("127.0.0.1", v.port))
                # let the stub read (asyncio reads one datagram per loop pass): a flood
                # would only overflow the kernel's socket buffer, which is not the stub's doing
                await asyncio.sleep(0.001)
                if i % 50 == 0:
                    s.sendto(bytes(bad_crc), ("127.0.0.1", v.port))
                    s.sendto(good[: len(good) // 2], ("127.0.0.1", v.port))
                    s.sendto(b"\xfd" + bytes(5), ("127.0.0.1", v.port))
            s.sendto(unknown_cmd.pack(v.mav), ("127.0.0.1", v.port))
            await asyncio.sleep(0.5)
        assert v.recorder.counts["BAD_DATA"] > 0
        assert v.recorder.counts["HANDLER_ERROR"] == 0, v.recorder.last_error
        assert v.recorder.counts["UNSUPPORTED_COMMAND"] >= 1, v.recorder.counts
        assert not v.sim.landed and v.sim.mode is StubMode.HOLD and v.sim.armed
        np.testing.assert_allclose(v.sim.state.p_enu_m, p_before, atol=0.1)
        # and it still obeys MAVSDK
        await act.land()
        await first(tel.subscribe_landed_state(), 15.0, lambda s: s == LandedState.ON_GROUND)


async def test_that_kill_stops_the_motors_and_disarm_in_air_is_denied(stub):
    v = stub.vehicles[0]
    async with mavsdk_system(v.mavsdk_url) as system:
        act, tel = await _airborne(system, v)
        with pytest.raises(ActionError):
            await act.disarm()
        assert v.sim.armed
        await act.kill()
        assert not v.sim.armed
        await wait_for(lambda: v.sim.crashed is not None, 5.0, "crash after kill")
        assert await first(tel.subscribe_armed(), 3.0, lambda a: not a) is False
        kill = [c for c in v.recorder.commands if c.fields["command"] == 400][-1]
        assert kill.fields["params"][1] == 21196 and kill.fields["result"] == "ACCEPTED"
