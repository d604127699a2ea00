"""The vehicle link against the stub PX4 vehicle, through the real MAVSDK binding over UDP."""

import asyncio
import threading

import numpy as np
import pytest

from aaal_flight.edges.vehicle_link import VehicleLink, VehicleLinkConfig, VehicleLinkError
from mocap.base.frames import quat_to_rotmat
from mocap.base.ports import free_udp_port
from sim_stub.world import running_stub

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


async def _fly_to_offboard(link: VehicleLink) -> None:
    await link.wait_healthy()
    await link.configure_params(0.5)
    await link.arm()
    await link.takeoff(1.5)
    await link.wait_until(lambda: link.telemetry.p_enu_m[2] > 1.3, 15, "take-off")
    await link.start_offboard(lambda: (LEVEL, 0.5))


async def test_that_offboard_attitude_flies_and_a_silent_loop_trips_px4s_failsafe():
    async with running_stub(vehicles=1, gps=True) as world:
        stub = world.vehicles[0]
        async with VehicleLink(VehicleLinkConfig(url=stub.mavsdk_url)) as link:
            await _fly_to_offboard(link)
            assert link.telemetry.flight_mode == "OFFBOARD"
            # 0.2 rad roll to the left in FLU (about +x): the body y axis tilts up
            roll = np.array([np.cos(0.1), np.sin(0.1), 0.0, 0.0])
            def rolled() -> bool:
                return bool(np.isclose(quat_to_rotmat(link.telemetry.q_wxyz)[2, 1],
                                       np.sin(0.2), atol=0.03))

            # streamed until the vehicle has followed (0.8 s on an idle machine), not for a
            # fixed 0.8 s of wall time that a starved stub may have simulated only half of
            clock = asyncio.get_running_loop().time
            t_end, k = clock() + 5.0, 0
            while not (k >= 80 and rolled()) and clock() < t_end:
                link.send_attitude(roll, 0.5)
                await asyncio.sleep(0.01)
                k += 1
            got = stub.recorder.attitude_targets[-1].fields["q_enu_flu_wxyz"]
            assert np.allclose(got, roll, atol=1e-6)  # ENU/FLU → NED/FRD → back, exactly
            assert rolled()  # and the vehicle followed it (telemetry, ENU)
            # stop sending: no MAVSDK resender keeps it alive; COM_OF_LOSS_T = 0.5 s → the
            # shipped COM_OBL_RC_ACT, hold (docs/safety.md: never a land onto the moving pad)
            await link.wait_until(lambda: link.telemetry.flight_mode == "HOLD", 3.0,
                                  "PX4's offboard-loss failsafe")


async def test_that_offboard_requested_without_a_setpoint_stream_is_refused():
    # PX4 switches to OFFBOARD only while setpoints arrive: the caller streams first
    async with running_stub(vehicles=1, gps=True) as world:
        async with VehicleLink(VehicleLinkConfig(url=world.vehicles[0].mavsdk_url)) as link:
            await link.wait_healthy()
            await link.arm()
            await link.takeoff(1.5)
            # HOLD at the take-off altitude: right after arming the mode still reads HOLD
            await link.wait_until(lambda: link.telemetry.flight_mode == "HOLD"
                                  and link.telemetry.p_enu_m[2] > 1.3, 15, "take-off")
            with pytest.raises(VehicleLinkError, match="refused OFFBOARD"):
                await link.request_offboard()
            assert link.telemetry.flight_mode == "HOLD"


async def test_that_the_watchdog_hold_works_from_another_thread():
    async with running_stub(vehicles=1, gps=True) as world:
        async with VehicleLink(VehicleLinkConfig(url=world.vehicles[0].mavsdk_url)) as link:
            await _fly_to_offboard(link)
            th = threading.Thread(target=link.hold_nowait)  # as the loop watchdog does
            th.start()
            th.join()
            await link.wait_until(lambda: link.telemetry.flight_mode == "HOLD", 3.0, "hold")
            th = threading.Thread(target=link.land_nowait)  # its escalation: frozen for good
            th.start()
            th.join()
            await link.wait_until(lambda: link.telemetry.flight_mode == "LAND", 3.0, "land")


async def test_that_an_unreachable_vehicle_is_a_clear_error():
    port = free_udp_port()
    link = VehicleLink(VehicleLinkConfig(url=f"udpin://127.0.0.1:{port}",
                                         connect_timeout_s=0.5))
    with pytest.raises(VehicleLinkError, match="no PX4 autopilot answered"):
        await link.connect()


async def test_that_a_hover_thrust_mismatch_is_refused_before_arming():
    async with running_stub(vehicles=1, gps=True) as world:
        stub = world.vehicles[0]
        async with VehicleLink(VehicleLinkConfig(url=stub.mavsdk_url)) as link:
            await link.wait_healthy()
            with pytest.raises(VehicleLinkError, match="MPC_THR_HOVER"):
                await link.configure_params(0.75)
            assert not stub.sim.armed


def _spoof_attitude(port: int, stop: threading.Event, *, system: int, component: int) -> int:
    """Another process's view: ATTITUDE_QUATERNION at 80° roll sent to the app's UDP port."""
    from pymavlink import mavutil
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=system,
                                   source_component=component, dialect="common")
    a = np.radians(80.0) / 2  # FRD roll 80°: q = (cos, sin, 0, 0)
    n = 0
    try:
        while not stop.is_set() and n < 200:  # bounded: at most 200 messages, 4 s
            m.mav.attitude_quaternion_send(10_000 + n, float(np.cos(a)), float(np.sin(a)),
                                           0.0, 0.0, 0.0, 0.0, 0.0)
            n += 1
            stop.wait(0.02)
    finally:
        m.close()
    return n


@pytest.mark.parametrize("system, component", [(1, 0), (1, 42)])
async def test_that_attitude_from_another_component_is_ignored_and_counted(system, component):
    # Before, compid 0 was taken as the autopilot: an 80° stream from another process made
    # the app kill the motors in the air.
    tilts: list[float] = []

    def on_attitude(t: float, q: np.ndarray) -> None:
        tilts.append(float(np.degrees(np.arccos(np.clip(quat_to_rotmat(q)[2, 2], -1, 1)))))

    async with running_stub(vehicles=1, gps=True) as world:
        stub = world.vehicles[0]
        port = int(stub.mavsdk_url.rsplit(":", 1)[1])
        async with VehicleLink(VehicleLinkConfig(url=stub.mavsdk_url),
                               on_attitude=on_attitude) as link:
            await link.wait_until(lambda: len(tilts) > 5, 10, "attitude telemetry")
            stop = threading.Event()
            task = asyncio.create_task(asyncio.to_thread(
                _spoof_attitude, port, stop, system=system, component=component))
            await link.wait_until(lambda: link.telemetry_foreign >= 20, 10, "spoofed messages")
            stop.set()
            sent = await task
    assert sent >= 20
    assert max(tilts) < 10.0, "a spoofed attitude reached the app"


async def test_that_only_the_configured_system_id_is_connected_to():
    async with running_stub(vehicles=1, gps=True) as world:
        cfg = VehicleLinkConfig(url=world.vehicles[0].mavsdk_url, system_id=7,
                                connect_timeout_s=3.0)
        with pytest.raises(VehicleLinkError,
                           match=r"as system id 7 .*heard only system\(s\) \[1\]"):
            async with VehicleLink(cfg):
                pass


async def test_that_a_refused_offboard_request_is_asked_again_with_the_stream_going_on():
    # 0.3 s of pre-stream is short of PX4's window (the stub's 1 s of > 2 Hz, as on a starved
    # machine): the first DO_SET_MODE is refused; the stream runs on beside the command and
    # the retry, and the second one is taken. Before, the first refusal ended the flight.
    async with running_stub(vehicles=1, gps=True) as world:
        stub = world.vehicles[0]
        cfg = VehicleLinkConfig(url=stub.mavsdk_url, offboard_prestream_s=0.3)
        async with VehicleLink(cfg) as link:
            await _fly_to_offboard(link)
            assert link.telemetry.flight_mode == "OFFBOARD"
            assert len(link.offboard_refusals) == 1, link.offboard_refusals
            assert "refused OFFBOARD" in link.offboard_refusals[0]
            denied = [e for e in stub.sim.events if e.kind == "denied"]
            assert denied and "setpoint" in denied[0].detail, stub.sim.events[-5:]
