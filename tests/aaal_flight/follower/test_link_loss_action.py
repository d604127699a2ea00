"""The offboard-loss action the app sets (``vehicle.params.com_obl_rc_act``) over a moving pad.

When the companion link dies (or the app does), only PX4 acts: after ``COM_OF_LOSS_T`` it runs
``COM_OBL_RC_ACT``. PX4's Land goes straight down at ``MPC_LAND_SPEED`` onto whatever part of
the moving carrier is under the follower then (the CI row ``link_loss`` q = 1 did so once:
"off-pad touchdown 0.49 m from pad centre"). What the app ships must keep the follower off the
carrier: in the stub world (PX4's rules, the carrier's top as a surface) the follower tracking
low over the moving pad loses its setpoints and must never touch the carrier.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from aaal_flight.edges.vehicle_config import PX4Params
from aaal_flight.follower.config import load_flight_config
from sim_stub.position_controller import PositionSetpoint
from sim_stub.px4_estimator import GeoOrigin
from sim_stub.px4_modes import FlightMode
from sim_stub.px4_vehicle import CmdResult
from sim_stub.vehicle_config import StubVehicleConfig
from sim_stub.world import StubWorld
from tests.sim_stub.conftest import ARENA_EKF2_PARAMS

REPO = Path(__file__).resolve().parents[3]
DT = 0.01  # the stub world steps at any rate; 100 Hz keeps this file ~19 s
ORIGIN = GeoOrigin(52.0, 4.37, 0.0)


def _shipped_actions() -> dict[str, int]:
    return {"default": PX4Params().com_obl_rc_act,
            **{name: load_flight_config(REPO / "configs" / name).vehicle.params.com_obl_rc_act
               for name in ("dry_run.toml", "arena_mocap.toml")}}


def _fly(world: StubWorld, seconds: float, t: float, each=None) -> float:
    f = world.vehicle("follower").sim
    for _ in range(int(round(seconds / DT))):
        t += DT
        if not f.nav.gps and round(t / DT) % 3 == 0:  # indoors: the mocap's EV at ~33 Hz
            f.ev_sample(t, f.state.p_enu_m.copy())
        if each is not None:
            each(t)
        world.step(t, DT)
    return t


def _lose_link_over_the_moving_pad(action: int, speed_m_s: float, height_m: float,
                                   gps: bool) -> dict:
    """The follower tracks ``height_m`` over the pad of a carrier flying east at
    ``speed_m_s``; then its setpoints stop for 6 s. Returns what the follower did."""
    world = StubWorld([
        StubVehicleConfig(name="follower", system_id=1, gps=gps, p0_enu_m=(0.0, 0.0, 0.0),
                          param_overrides=(("COM_OF_LOSS_T", 0.5),
                                           ("COM_OBL_RC_ACT", float(action)),
                                           *(() if gps else ARENA_EKF2_PARAMS.items()))),
        StubVehicleConfig(name="carrier", system_id=2, gps=True, p0_enu_m=(0.0, 2.0, 0.0))])
    f, cr = world.vehicle("follower").sim, world.vehicle("carrier").sim
    t = 0.0
    if not gps:  # indoors: the arena's EV (the truth, as a perfect mocap) and the origin
        f.set_gps_global_origin(t, ORIGIN)
        t = _fly(world, 0.5, t)
    for v in (f, cr):
        assert v.arm(t)[0] is CmdResult.ACCEPTED
        assert v.takeoff(t)[0] is CmdResult.ACCEPTED
    t = _fly(world, 6.0, t)
    t_go = t + 2.0
    pad_dz = world.vehicle("carrier").cfg.pad_height_m

    def carrier(t: float) -> None:
        x = speed_m_s * max(0.0, t - t_go)
        cr.set_position_target(t, PositionSetpoint(
            p_enu_m=np.array([x, 2.0, 1.0]),
            v_enu_m_s=np.array([speed_m_s if t > t_go else 0.0, 0.0, 0.0])))

    def both(t: float) -> None:
        carrier(t)
        c = cr.state
        f.set_position_target(t, PositionSetpoint(
            p_enu_m=np.array([c.p_enu_m[0], c.p_enu_m[1], c.p_enu_m[2] + pad_dz + height_m]),
            v_enu_m_s=c.v_enu_m_s.copy()))

    t = _fly(world, 1.1, t, both)
    assert cr.set_mode(t, FlightMode.OFFBOARD)[0] is CmdResult.ACCEPTED
    assert f.set_mode(t, FlightMode.OFFBOARD)[0] is CmdResult.ACCEPTED
    t = _fly(world, 6.0, t, both)  # tracking the moving pad, at speed
    assert np.hypot(*(f.state.p_enu_m[:2] - cr.state.p_enu_m[:2])) < 0.15
    low = [np.inf]

    def lost(t: float) -> None:  # the link is gone: the carrier flies on, PX4 hears nothing
        carrier(t)
        low[0] = min(low[0], f.state.p_enu_m[2] - (cr.state.p_enu_m[2] + pad_dz))

    _fly(world, 6.0, t, lost)
    return {"crashed": f.crashed, "landed": f.landed, "mode": f.mode,
            "lowest_over_pad_m": low[0]}


# the speeds and heights where PX4's Land comes down on the carrier's top, off the pad (a scan
# of 0.2–0.8 m/s × 0.2–0.6 m: 3 of 12; the rest land on the pad or miss the carrier), and a fast one
OFF_PAD_FOR_LAND = [(0.4, 0.6), (0.6, 0.6), (0.8, 0.4)]


@pytest.mark.parametrize("speed_m_s,height_m", [*OFF_PAD_FOR_LAND, (1.5, 0.8)])
def test_that_the_shipped_offboard_loss_action_never_puts_the_follower_on_the_moving_carrier(
        speed_m_s: float, height_m: float) -> None:
    by_action = {a: w for w, a in _shipped_actions().items()}  # each distinct action flown once
    for action, where in by_action.items():
        out = _lose_link_over_the_moving_pad(action, speed_m_s, height_m, gps=True)
        assert out["crashed"] is None, (where, out)
        assert not out["landed"] and out["mode"] is FlightMode.HOLD, (where, out)
        assert out["lowest_over_pad_m"] > 0.5 * height_m, (where, out)


def test_that_indoors_the_hold_runs_on_the_origin_the_bridge_sets() -> None:
    # Hold needs a global position (commander's mode requirements): indoors EKF2 has one once
    # the origin is set, which the arena's bring-up and ev-bridge do (ev.set_origin)
    action = load_flight_config(REPO / "configs" / "arena_mocap.toml").vehicle.params.com_obl_rc_act
    out = _lose_link_over_the_moving_pad(action, 0.6, 0.6, gps=False)
    assert out["crashed"] is None and not out["landed"], out
    assert out["mode"] is FlightMode.HOLD and out["lowest_over_pad_m"] > 0.3, out


def test_that_px4_land_as_the_offboard_loss_action_lands_on_the_moving_carrier() -> None:
    # the old shipped action (COM_OBL_RC_ACT = 4), for contrast: this is what the row found
    for speed_m_s, height_m in OFF_PAD_FOR_LAND:
        out = _lose_link_over_the_moving_pad(4, speed_m_s, height_m, gps=True)
        assert out["crashed"] is not None and "off-pad" in out["crashed"], out
