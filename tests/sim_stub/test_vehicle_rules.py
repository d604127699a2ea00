"""The PX4-like rules of the stub vehicle, on a fake clock (no sockets, no sleeps)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap.base.frames import quat_from_yaw, tilt_rad
from sim_stub.params import MAV_PARAM_TYPE_INT32, ParamStore, decode_value, encode_value
from sim_stub.px4_modes import FlightMode, decode_custom_mode, encode_custom_mode
from sim_stub.px4_vehicle import AttitudeTarget, CmdResult, Px4Vehicle
from sim_stub.quadrotor import Ground
from sim_stub.vehicle_config import StubVehicleConfig
from sim_stub.world import StubWorld

DT = 0.005


class Clock:
    def __init__(self, v: Px4Vehicle) -> None:
        self.v, self.t = v, 0.0

    def run(self, seconds: float, ground: Ground | None = None, each=None) -> None:
        for _ in range(int(round(seconds / DT))):
            self.t += DT
            if each is not None:
                each(self.t)
            self.v.step(self.t, DT, ground or Ground(0.0))


def flying_vehicle(**params) -> tuple[Px4Vehicle, Clock]:
    # the outdoor (GPS) vehicle: these rules do not depend on the position source
    v = Px4Vehicle(params=ParamStore(overrides=params), gps=True)
    c = Clock(v)
    assert v.arm(0.0)[0] is CmdResult.ACCEPTED
    assert v.takeoff(0.0)[0] is CmdResult.ACCEPTED
    c.run(4.0)
    assert not v.landed
    return v, c


def test_that_px4_custom_mode_encoding_matches_px4_union():
    # OFFBOARD is main mode 6 in byte 2; AUTO_LOITER is main 4, sub 3 in byte 3.
    assert encode_custom_mode(FlightMode.OFFBOARD) == 6 << 16
    assert encode_custom_mode(FlightMode.HOLD) == (4 << 16) | (3 << 24)
    for mode in FlightMode:
        # PX4 reports its failsafe Descend as AUTO LAND: it reads back as Land
        want = FlightMode.LAND if mode is FlightMode.DESCEND else mode
        assert decode_custom_mode(encode_custom_mode(mode)) is want


def test_that_int_params_use_px4_bytewise_encoding():
    spec = ParamStore().spec("COM_OBL_RC_ACT")
    assert spec.type == MAV_PARAM_TYPE_INT32
    wire = encode_value(spec, 4)
    assert wire != 4.0  # the bytes of int32 4, not the float 4.0
    assert decode_value(spec, wire) == 4


def test_that_out_of_bounds_param_is_refused():
    store = ParamStore()
    with pytest.raises(ValueError, match="COM_OF_LOSS_T"):
        store.set("COM_OF_LOSS_T", -1.0)
    assert store.get("COM_OF_LOSS_T") == 1.0


def test_that_takeoff_climbs_to_mis_takeoff_alt_then_holds():
    v, c = flying_vehicle(MIS_TAKEOFF_ALT=3.0)
    c.run(4.0)
    assert v.mode is FlightMode.HOLD
    assert v.state.p_enu_m[2] == pytest.approx(3.0, abs=0.1)


def test_that_takeoff_is_denied_when_disarmed():
    v = Px4Vehicle(gps=True)
    assert v.takeoff(0.0)[0] is CmdResult.DENIED


def test_that_offboard_is_refused_without_a_setpoint_stream():
    v, c = flying_vehicle()
    assert v.set_mode(c.t, FlightMode.OFFBOARD)[0] is CmdResult.DENIED
    # one setpoint is not a stream
    v.set_attitude_target(c.t, AttitudeTarget(quat_from_yaw(0.0), 0.5))
    assert v.set_mode(c.t, FlightMode.OFFBOARD)[0] is CmdResult.DENIED
    # 1 Hz for 3 s is below PX4's 2 Hz
    for _ in range(3):
        c.run(1.0)
        v.set_attitude_target(c.t, AttitudeTarget(quat_from_yaw(0.0), 0.5))
    assert v.set_mode(c.t, FlightMode.OFFBOARD)[0] is CmdResult.DENIED
    assert v.mode is FlightMode.HOLD


def test_that_offboard_is_accepted_after_one_second_of_20hz_setpoints():
    v, c = flying_vehicle()

    def stream(t):
        if round(t / DT) % 10 == 0:
            v.set_attitude_target(t, AttitudeTarget(quat_from_yaw(0.0), 0.5))

    c.run(0.6, each=stream)
    assert v.set_mode(c.t, FlightMode.OFFBOARD)[0] is CmdResult.DENIED
    c.run(0.6, each=stream)
    assert v.set_mode(c.t, FlightMode.OFFBOARD)[0] is CmdResult.ACCEPTED
    assert v.mode is FlightMode.OFFBOARD


@pytest.mark.parametrize("action, mode, armed", [
    (0, FlightMode.HOLD, True), (5, FlightMode.HOLD, True), (4, FlightMode.LAND, True),
    (7, FlightMode.HOLD, False)])
def test_that_offboard_loss_fires_the_com_obl_rc_act_action_after_com_of_loss_t(
        action, mode, armed):
    v, c = flying_vehicle(COM_OF_LOSS_T=0.8, COM_OBL_RC_ACT=action)
    for _ in range(30):
        c.run(0.05)
        v.set_attitude_target(c.t, AttitudeTarget(quat_from_yaw(0.0), 0.5))
    assert v.set_mode(c.t, FlightMode.OFFBOARD)[0] is CmdResult.ACCEPTED
    c.run(0.7)  # silence shorter than COM_OF_LOSS_T: still offboard
    assert v.mode is FlightMode.OFFBOARD
    c.run(0.2)
    assert v.mode is mode
    assert v.armed is armed
    assert any(e.kind == "offboard_loss" for e in v.events)


def test_that_offboard_attitude_setpoint_drives_the_attitude():
    v, c = flying_vehicle()
    q_sp = np.array([math.cos(0.1), math.sin(0.1), 0.0, 0.0])  # 0.2 rad roll
    def stream(t):
        v.set_attitude_target(t, AttitudeTarget(q_sp, 0.52))
    c.run(1.1, each=stream)
    assert v.set_mode(c.t, FlightMode.OFFBOARD)[0] is CmdResult.ACCEPTED
    c.run(0.5, each=stream)
    assert tilt_rad(v.state.q_wxyz) == pytest.approx(0.2, abs=0.01)
    assert v.command[1] == pytest.approx(0.52)


def test_that_disarm_in_air_is_denied_unless_forced():
    v, c = flying_vehicle()
    assert v.disarm(c.t)[0] is CmdResult.DENIED
    assert v.armed
    assert v.disarm(c.t, force=True)[0] is CmdResult.ACCEPTED
    assert not v.armed


def test_that_kill_in_air_ends_in_a_hard_touchdown_crash():
    v, c = flying_vehicle()
    v.disarm(c.t, force=True)
    c.run(2.0)
    assert v.landed
    assert v.crashed is not None and "hard touchdown" in v.crashed


def test_that_land_touches_down_softly_and_auto_disarms_after_com_disarm_land():
    v, c = flying_vehicle(COM_DISARM_LAND=1.0)
    v.land(c.t)
    c.run(6.0)
    assert v.landed and v.crashed is None
    t_landed = next(e.t_s for e in v.events if e.kind == "landed")
    t_disarm = next(e.t_s for e in v.events if e.kind == "disarmed")
    assert t_disarm - t_landed == pytest.approx(1.0, abs=2 * DT)


def test_that_position_setpoint_is_tracked():
    from sim_stub.position_controller import PositionSetpoint
    v, c = flying_vehicle()
    sp = PositionSetpoint(p_enu_m=np.array([2.0, -1.0, 3.0]), yaw_enu_rad=0.5)
    def stream(t):
        v.set_position_target(t, sp)
    c.run(1.1, each=stream)
    assert v.set_mode(c.t, FlightMode.OFFBOARD)[0] is CmdResult.ACCEPTED
    c.run(8.0, each=stream)
    np.testing.assert_allclose(v.state.p_enu_m, [2.0, -1.0, 3.0], atol=0.05)
    assert v.yaw_enu_rad == pytest.approx(0.5, abs=0.02)


def _pair_world() -> StubWorld:
    return StubWorld([StubVehicleConfig(name="follower", system_id=1, gps=True),
                      StubVehicleConfig(name="carrier", system_id=2, p0_enu_m=(3.0, 0.0, 0.0),
                                        gps=True)])


def _fly_world(world: StubWorld, seconds: float, t0: float, each=None) -> float:
    t = t0
    for _ in range(int(round(seconds / DT))):
        t += DT
        if each is not None:
            each(t)
        world.step(t, DT)
    return t


def test_that_follower_landing_on_the_pad_rests_on_it_and_moves_with_it():
    world = _pair_world()
    f, cr = world.vehicle("follower").sim, world.vehicle("carrier").sim
    from sim_stub.position_controller import PositionSetpoint
    for v in (f, cr):
        v.arm(0.0)
        v.takeoff(0.0)
    t = _fly_world(world, 5.0, 0.0)
    # carrier to 1 m, then moving east at 0.5 m/s; follower hovers above the pad and lands
    def carrier_sp(t):
        cr.set_position_target(t, PositionSetpoint(
            p_enu_m=np.array([3.0 + 0.5 * max(0.0, t - 12.0), 0.0, 1.0]),
            v_enu_m_s=np.array([0.5 if t > 12.0 else 0.0, 0.0, 0.0])))
        f.set_position_target(t, PositionSetpoint(p_enu_m=np.array(
            [cr.state.p_enu_m[0], cr.state.p_enu_m[1], 2.5])))
    t = _fly_world(world, 1.1, t, carrier_sp)
    assert cr.set_mode(t, FlightMode.OFFBOARD)[0] is CmdResult.ACCEPTED
    assert f.set_mode(t, FlightMode.OFFBOARD)[0] is CmdResult.ACCEPTED
    t = _fly_world(world, 6.0, t, carrier_sp)
    def follower_lands(t):
        carrier_sp(t)
        c = cr.state
        f.set_position_target(t, PositionSetpoint(
            p_enu_m=np.array([c.p_enu_m[0], c.p_enu_m[1], np.nan]),
            v_enu_m_s=np.array([c.v_enu_m_s[0], c.v_enu_m_s[1], -0.4])))
    t = _fly_world(world, 5.0, t, follower_lands)
    assert f.crashed is None
    assert f.landed
    pad_z = cr.state.p_enu_m[2] + 0.1
    assert f.state.p_enu_m[2] == pytest.approx(pad_z, abs=0.01)
    np.testing.assert_allclose(f.state.v_enu_m_s, cr.state.v_enu_m_s, atol=1e-9)
    assert cr.state.v_enu_m_s[0] == pytest.approx(0.5, abs=0.05)


def test_that_an_off_pad_touchdown_on_the_carrier_is_a_crash():
    world = _pair_world()
    f = world.vehicle("follower").sim
    f.arm(0.0)
    f.takeoff(0.0)
    t = _fly_world(world, 5.0, 0.0)
    # carrier stays on the floor (top at 0.1 m); follower descends 0.45 m off its centre
    from sim_stub.position_controller import PositionSetpoint
    sp = PositionSetpoint(p_enu_m=np.array([2.55, 0.0, np.nan]),
                          v_enu_m_s=np.array([np.nan, np.nan, -0.5]))
    t = _fly_world(world, 1.1, t, lambda t: f.set_position_target(t, sp))
    f.set_mode(t, FlightMode.OFFBOARD)
    _fly_world(world, 8.0, t, lambda t: f.set_position_target(t, sp))
    assert f.crashed is not None and "off-pad" in f.crashed
    assert not f.armed


def test_that_the_battery_drains_faster_in_flight_than_on_the_ground():
    v = Px4Vehicle(gps=True)
    c = Clock(v)
    c.run(5.0)
    idle = v.battery.used_mah
    v.arm(c.t)
    v.takeoff(c.t)
    c.run(5.0)
    assert v.battery.used_mah - idle > 10 * idle > 0
    assert v.battery.remaining < 1.0 and v.battery.voltage_v < 4 * 4.2


def test_that_the_position_controller_respects_the_tilt_limit_and_ignored_axes():
    from sim_stub.position_controller import (
        PositionController,
        PositionGains,
        PositionSetpoint,
    )
    ctrl = PositionController(PositionGains(tilt_max_rad=math.radians(30.0)))
    far = PositionSetpoint(p_enu_m=np.array([100.0, 0.0, 0.0]))
    q, thrust = ctrl.update(0.005, np.zeros(3), np.zeros(3), 0.0, far)
    assert tilt_rad(q) == pytest.approx(math.radians(30.0), abs=1e-6)
    assert 0.0 < thrust <= 1.0
    # only a vertical velocity: no horizontal command, so the attitude stays level
    ctrl.reset()
    up = PositionSetpoint(v_enu_m_s=np.array([np.nan, np.nan, 1.0]))
    q, thrust = ctrl.update(0.005, np.zeros(3), np.zeros(3), 0.3, up)
    assert tilt_rad(q) == pytest.approx(0.0, abs=1e-9)
    assert thrust > 0.5  # climbing: more than hover
