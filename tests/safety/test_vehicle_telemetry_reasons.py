"""The vehicle's telemetry, watched stream by stream, and a KILL that needs two sources.

Before: an 80° ATTITUDE_QUATERNION stream sent from another process as system 1 / component 1
killed the motors in the dry run (the vehicle's attitude alone was enough for a KILL); a silent
or NaN attitude, a stale heartbeat or flight mode and a dead telemetry task had no reason of
their own (they rode on TELEMETRY_LOST / LINK_LOST, or on nothing at all).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from safety.actions import Action, Reason
from tests.safety.test_supervisor import run

FLIPPED = np.array([math.cos(0.7), math.sin(0.7), 0.0, 0.0])  # 80° of roll


def test_that_a_spoofed_tilt_on_a_hovering_vehicle_lands_and_never_kills(sup, clock):
    out = run(sup, clock, 2.0, q_wxyz=FLIPPED)  # the position stream: hovering, not falling
    assert out.action is Action.LAND
    assert Reason.ATTITUDE_FAILURE in out.triggers
    assert Reason.ATTITUDE_FAILURE_CONFIRMED not in out.triggers
    assert run(sup, clock, 1.0).action is Action.LAND  # latched until disarm


def test_that_the_followers_mocap_attitude_agreeing_confirms_the_kill(sup, clock):
    out = run(sup, clock, 0.4, q_wxyz=FLIPPED, q_mocap_wxyz=FLIPPED, t_mocap_s=lambda t: t)
    assert out.action is Action.KILL and Reason.ATTITUDE_FAILURE_CONFIRMED in out.triggers


def test_that_a_level_or_stale_mocap_attitude_does_not_confirm_it(sup, clock):
    level = np.array([1.0, 0.0, 0.0, 0.0])
    assert run(sup, clock, 1.0, q_wxyz=FLIPPED, q_mocap_wxyz=level,
               t_mocap_s=lambda t: t).action is Action.LAND
    assert run(sup, clock, 1.0, q_wxyz=FLIPPED, q_mocap_wxyz=FLIPPED,
               t_mocap_s=lambda t: t - 1.0).action is Action.LAND


def test_that_a_fall_without_tilt_is_no_attitude_failure(sup, clock):
    out = run(sup, clock, 1.0, v_enu_m_s=np.array([0.0, 0.0, -2.0]))
    assert Reason.ATTITUDE_FAILURE not in out.triggers and out.action < Action.LAND


@pytest.mark.parametrize("changes, reason", [
    ({"t_attitude_s": lambda t: t - 0.6}, Reason.ATTITUDE_LOST),
    ({"t_attitude_s": None}, Reason.ATTITUDE_LOST),
    ({"t_heartbeat_s": lambda t: t - 3.5}, Reason.HEARTBEAT_LOST),
    ({"telemetry_tasks_ok": False}, Reason.TELEMETRY_TASK_DEAD),
])
def test_that_each_vehicle_stream_has_its_own_reason_and_lands(sup, clock, changes, reason):
    out = run(sup, clock, 0.04, **changes)
    assert out.action is Action.LAND and reason in out.triggers
    # its own reason: not folded into the position watchdog or MAVSDK's connection state
    assert Reason.TELEMETRY_LOST not in out.triggers and Reason.LINK_LOST not in out.triggers
    assert run(sup, clock, 1.0).action is Action.LAND
    assert reason in run(sup, clock, 0.02, armed=False).cleared


def test_that_a_stale_flight_mode_holds_until_it_updates_again(sup, clock):
    out = run(sup, clock, 0.04, t_flight_mode_s=lambda t: t - 3.5)
    assert out.action is Action.HOLD and Reason.FLIGHT_MODE_STALE in out.triggers
    assert run(sup, clock, 1.0).action is Action.NONE


def test_that_the_ages_are_in_the_record(sup, clock):
    rec = run(sup, clock, 0.04, t_heartbeat_s=lambda t: t - 1.0).record()
    assert rec["measures"]["age_heartbeat_s"] == pytest.approx(1.0)
    assert {"age_attitude_s", "age_flight_mode_s"} <= set(rec["measures"])
