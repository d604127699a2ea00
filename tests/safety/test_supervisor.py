"""Each trigger of the supervisor, from the fault to the action, its clear condition and
the command it sends (fake clock, one tick per 20 ms)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from mocap.base.frames import quat_from_yaw, quat_multiply, quat_to_rotmat, tilt_rad
from safety.actions import Action, Operator, Reason
from safety.config import FenceConfig, SafetyConfig, WatchdogConfig
from safety.supervisor import Supervisor
from tests.safety.helpers import LEVEL, FakeClock, healthy


def run(sup: Supervisor, clock: FakeClock, seconds: float, **changes):
    """Tick for ``seconds`` with the given changes to a healthy input; the last output."""
    out = None
    for _ in range(max(1, round(seconds / clock.period_s))):
        t = clock.tick()
        ch = {k: (v(t) if callable(v) else v) for k, v in changes.items()}
        out = sup.step(healthy(t, **ch))
    return out


def test_that_a_healthy_hover_passes_unchanged(sup, clock):
    out = run(sup, clock, 0.5)
    assert out.action is Action.NONE and out.source == "controller" and out.triggers == ()
    assert np.allclose(out.q_wxyz, [1, 0, 0, 0]) and out.thrust_norm == 0.5


def test_that_tilt_is_limited_toward_level_keeping_the_yaw(sup, clock):
    yaw = 0.7
    tilt = np.array([math.cos(0.4), math.sin(0.4), 0.0, 0.0])  # 45.8° about x
    cmd = quat_multiply(tilt, quat_from_yaw(yaw))
    out = run(sup, clock, 0.5, cmd_q_wxyz=cmd)
    assert out.action is Action.LIMIT and Reason.TILT_LIMITED in out.triggers
    assert tilt_rad(out.q_wxyz) == pytest.approx(math.radians(35.0))
    # Tilted back about the same axis: the thrust axis stays in the commanded vertical plane.
    z_cmd, z_out = quat_to_rotmat(cmd)[:, 2], quat_to_rotmat(out.q_wxyz)[:, 2]
    assert math.atan2(z_out[1], z_out[0]) == pytest.approx(math.atan2(z_cmd[1], z_cmd[0]))
    assert 2 * math.atan2(out.q_wxyz[3], out.q_wxyz[0]) == pytest.approx(yaw)


def test_that_thrust_is_clamped_and_rate_limited(sup, clock):
    run(sup, clock, 0.1)
    out = run(sup, clock, 0.02, cmd_thrust_norm=1.0)
    assert out.thrust_norm == pytest.approx(0.5 + 4.0 * 0.02)  # thrust_rate_max_per_s = 4
    assert Reason.RATE_LIMITED in out.triggers
    out = run(sup, clock, 1.0, cmd_thrust_norm=1.0)
    assert out.thrust_norm == 0.9 and Reason.THRUST_LIMITED in out.triggers


def test_that_a_nan_command_holds_and_clears_after_the_hold_time(sup, clock):
    out = run(sup, clock, 0.1, cmd_q_wxyz=np.array([np.nan, 0, 0, 1.0]))
    assert out.action is Action.HOLD and out.source == "hold"
    assert Reason.COMMAND_INVALID in out.triggers and np.all(np.isfinite(out.q_wxyz))
    out = run(sup, clock, 0.4)
    assert out.action is Action.HOLD  # clear_hold_s = 0.5 not yet passed
    out = run(sup, clock, 0.2)
    assert out.action is Action.NONE and Reason.COMMAND_INVALID not in out.triggers


def test_that_a_non_unit_command_is_normalized_with_a_warning(sup, clock):
    out = run(sup, clock, 0.1, cmd_q_wxyz=np.array([3.0, 0, 0, 0]))
    assert out.action is Action.WARN and Reason.COMMAND_NONUNIT in out.triggers
    assert np.allclose(out.q_wxyz, [1, 0, 0, 0])


def test_that_a_predicted_fence_breach_brakes_and_clears_once_stopped(sup, clock):
    # 2 m/s toward +x from x = 1.5: stop point 1.5 + 2·0.3 + 4/5 = 2.9 > 3 − 0.3 margin.
    out = run(sup, clock, 0.1, p_enu_m=np.array([1.5, 0, 1.5]),
              v_enu_m_s=np.array([2.0, 0, 0]))
    assert out.action is Action.HOLD and Reason.FENCE_PREDICTED in out.triggers
    z = quat_to_rotmat(out.q_wxyz)[:, 2]
    assert z[0] < 0  # thrust tilted against the velocity: braking
    out = run(sup, clock, 0.6, p_enu_m=np.array([1.5, 0, 1.5]))
    assert out.action is Action.NONE


def test_that_a_fence_hold_stays_while_the_command_would_carry_it_through(sup, clock):
    """Stopped short of the fence, the controller still chases a target beyond it: releasing
    the hold would fly into the fence, so it stays until the command itself is safe."""
    run(sup, clock, 0.1, p_enu_m=np.array([1.5, 0, 1.5]), v_enu_m_s=np.array([2.0, 0, 0]))
    east = np.array([math.cos(0.25), 0.0, math.sin(0.25), 0.0])  # 29° about +y: thrust east
    out = run(sup, clock, 1.0, p_enu_m=np.array([2.2, 0, 1.5]), cmd_q_wxyz=east)
    assert out.action is Action.HOLD and Reason.FENCE_PREDICTED in out.triggers
    west = np.array([math.cos(0.25), 0.0, -math.sin(0.25), 0.0])  # away from the fence
    out = run(sup, clock, 1.0, p_enu_m=np.array([2.2, 0, 1.5]), cmd_q_wxyz=west)
    assert out.action is Action.NONE  # a safe command releases it


def test_that_a_landing_descent_near_the_ground_is_no_predicted_breach(sup, clock):
    # descending at 0.7 m/s toward a pad standing on the floor: the landing itself
    out = run(sup, clock, 0.1, p_enu_m=np.array([0.0, 0, 0.48]),
              v_enu_m_s=np.array([0.0, 0, -0.7]))
    assert Reason.FENCE_PREDICTED not in out.triggers
    # the same speed up toward the ceiling (4 m) is one
    out = run(sup, clock, 0.1, p_enu_m=np.array([0.0, 0, 3.3]),
              v_enu_m_s=np.array([0.0, 0, 0.7]))
    assert Reason.FENCE_PREDICTED in out.triggers
    # and below the floor is still a breach
    out = run(sup, clock, 0.1, p_enu_m=np.array([0.0, 0, -0.6]))
    assert Reason.FENCE_BREACH in out.triggers


def test_that_an_actual_fence_breach_lands_and_latches_until_disarm(sup, clock):
    out = run(sup, clock, 0.1, p_enu_m=np.array([3.2, 0, 1.5]))
    assert out.action is Action.LAND and Reason.FENCE_BREACH in out.triggers
    out = run(sup, clock, 2.0)  # back inside: still latched
    assert out.action is Action.LAND and out.source == "land"
    assert out.thrust_norm < 0.5  # descending
    out = run(sup, clock, 0.02, armed=False)
    assert Reason.FENCE_BREACH in out.cleared and out.action is Action.NONE


def test_that_a_cylinder_fence_is_checked_by_radius(clock):
    sup = Supervisor(SafetyConfig(fence=FenceConfig(shape="cylinder", radius_m=2.0)))
    assert run(sup, clock, 0.1, p_enu_m=np.array([1.5, 1.5, 1.5])).action is Action.LAND


@pytest.mark.parametrize("field, coast, abort, coast_reason, abort_reason, cfg", [
    ("t_pose_s", 0.1, 0.5, Reason.POSE_COAST, Reason.POSE_LOST, WatchdogConfig()),
    ("t_camera_s", 0.15, 0.6, Reason.CAMERA_COAST, Reason.CAMERA_LOST,
     WatchdogConfig(camera_required=True)),
])
def test_that_stale_data_coasts_then_aborts(clock, field, coast, abort, coast_reason,
                                            abort_reason, cfg):
    sup = Supervisor(SafetyConfig(watchdog=cfg))
    run(sup, clock, 0.1)
    t_last = clock.t
    out = run(sup, clock, coast + 0.04, **{field: t_last})
    assert out.action is Action.LIMIT and coast_reason in out.triggers
    # Coasting tightens the tilt limit to coast_tilt_max_deg.
    tilted = np.array([math.cos(0.25), math.sin(0.25), 0.0, 0.0])  # 28.6°
    out = run(sup, clock, 0.1, cmd_q_wxyz=tilted, **{field: t_last})
    assert tilt_rad(out.q_wxyz) <= math.radians(20.0) + 1e-9
    out = run(sup, clock, abort, **{field: t_last})
    assert out.action is Action.LAND and abort_reason in out.triggers
    out = run(sup, clock, 1.0)  # fresh again: the abort stays
    assert out.action is Action.LAND


def test_that_a_lost_marker_holds_then_aborts(clock):
    sup = Supervisor(SafetyConfig(watchdog=WatchdogConfig(marker_required=True)))
    run(sup, clock, 0.1)
    t_last = clock.t
    out = run(sup, clock, 0.4, t_marker_s=t_last)
    assert out.action is Action.HOLD and Reason.MARKER_LOST in out.triggers
    out = run(sup, clock, 0.7)  # seen again for > clear_hold_s
    assert out.action is Action.NONE
    t_last = clock.t
    out = run(sup, clock, 2.2, t_marker_s=t_last)
    assert out.action is Action.LAND and Reason.MARKER_LOST_ABORT in out.triggers


def test_that_a_committed_touchdown_is_flown_blind_without_a_pose_abort(clock):
    """At q = 2 the camera loses the pad in the last centimetres: that is no reason to abort."""
    sup = Supervisor(SafetyConfig(watchdog=WatchdogConfig(marker_required=True,
                                                          camera_required=True)))
    run(sup, clock, 0.1, logic_q=1)
    t_last = clock.t
    out = run(sup, clock, 3.0, logic_q=2, t_marker_s=t_last, t_pose_s=t_last,
              t_camera_s=t_last)
    assert out.action < Action.HOLD
    assert not {Reason.POSE_LOST, Reason.MARKER_LOST_ABORT, Reason.CAMERA_LOST} & set(
        out.triggers)
    # the same blindness in approach (q = 1) aborts
    sup = Supervisor(SafetyConfig(watchdog=WatchdogConfig(marker_required=True)))
    run(sup, clock, 0.1, logic_q=1)
    t_last = clock.t
    out = run(sup, clock, 3.0, logic_q=1, t_marker_s=t_last, t_pose_s=t_last)
    assert out.action is Action.LAND


def test_that_a_frozen_loop_holds_then_lands_without_a_fresh_command(sup, clock):
    # The app's thread watchdog keeps calling step() with the last command: its age grows.
    run(sup, clock, 0.1)
    t_cmd = clock.t
    out = run(sup, clock, 0.14, cmd_t_s=t_cmd)
    assert out.action is Action.HOLD and Reason.COMMAND_STALE in out.triggers
    out = run(sup, clock, 0.2, cmd_t_s=t_cmd)
    assert out.action is Action.LAND and Reason.LOOP_FROZEN in out.triggers


def test_that_missed_deadlines_warn_after_a_few_periods():
    sup, clock = Supervisor(SafetyConfig()), FakeClock(period_s=0.05)  # deadline 0.03 s
    outs = [run(sup, clock, 0.05) for _ in range(6)]
    assert [Reason.LOOP_LATE in o.triggers for o in outs] == [False] * 5 + [True]


@pytest.mark.parametrize("changes, reason", [
    ({"link_ok": False}, Reason.LINK_LOST),
    ({"t_telemetry_s": lambda t: t - 0.6}, Reason.TELEMETRY_LOST),
    ({"p_enu_m": np.array([np.nan, 0, 1])}, Reason.STATE_INVALID),
    ({"q_wxyz": np.zeros(4)}, Reason.STATE_INVALID),
    ({"battery_frac": 0.1}, Reason.BATTERY_CRITICAL),
    ({"signal_abort": True}, Reason.SIGNAL_ABORT),
    ({"operator": Operator.LAND}, Reason.OPERATOR_LAND),
    ({"t_landing_start_s": lambda t: t - 121.0}, Reason.LANDING_TIMEOUT),
])
def test_that_each_abort_lands_and_latches_until_disarm(sup, clock, changes, reason):
    out = run(sup, clock, 0.04, **changes)
    assert out.action is Action.LAND and reason in out.activated + out.triggers
    assert run(sup, clock, 1.0).action is Action.LAND
    out = run(sup, clock, 0.02, armed=False)
    assert reason in out.cleared


def test_that_operator_hold_waits_for_resume(sup, clock):
    out = run(sup, clock, 0.02, operator=Operator.HOLD)
    assert out.action is Action.HOLD
    assert run(sup, clock, 2.0).action is Action.HOLD
    assert run(sup, clock, 0.02, operator=Operator.RESUME).action is Action.NONE


def test_that_resume_does_not_clear_an_abort(sup, clock):
    run(sup, clock, 0.02, operator=Operator.LAND)
    assert run(sup, clock, 0.02, operator=Operator.RESUME).action is Action.LAND


def test_that_kill_is_final_with_zero_thrust(sup, clock):
    out = run(sup, clock, 0.02, operator=Operator.KILL)
    assert out.action is Action.KILL and out.thrust_norm == 0.0 and out.source == "kill"
    for changes in ({}, {"armed": False}, {"operator": Operator.RESUME}):
        assert run(sup, clock, 0.5, **changes).action is Action.KILL


def test_that_a_flipped_falling_follower_is_killed_after_the_failure_time(sup, clock):
    flipped = np.array([math.cos(0.7), math.sin(0.7), 0.0, 0.0])  # 80°
    falling = np.array([0.0, 0.0, -2.0])  # what 80° of tilt does to the height (corroboration)
    assert run(sup, clock, 0.2, q_wxyz=flipped, v_enu_m_s=falling).action < Action.KILL
    assert run(sup, clock, 0.2, q_wxyz=flipped, v_enu_m_s=falling).action is Action.KILL


def test_that_a_short_tilt_spike_is_not_killed(sup, clock):
    flipped = np.array([math.cos(0.7), math.sin(0.7), 0.0, 0.0])
    run(sup, clock, 0.2, q_wxyz=flipped)
    assert run(sup, clock, 1.0).action is Action.NONE


def test_that_the_most_severe_action_wins(sup, clock):
    out = run(sup, clock, 0.04, operator=Operator.HOLD, ground_link_ok=False,
              signal_abort=True)
    assert {Reason.OPERATOR_HOLD, Reason.GROUND_LINK_LOST, Reason.SIGNAL_ABORT} <= set(
        out.triggers)
    assert out.action is Action.LAND


def test_that_time_going_backwards_holds_the_last_setpoint(sup, clock):
    run(sup, clock, 0.1)
    before = sup.step(healthy(clock.t + 0.02, cmd_thrust_norm=0.6))
    out = sup.step(healthy(clock.t - 0.01, cmd_thrust_norm=0.9))
    assert Reason.TIME_INVALID in out.triggers and out.action is Action.HOLD
    assert out.thrust_norm == before.thrust_norm and out.t_s == before.t_s
    # Judged on the last valid time, data stamped by a clock 1 s behind look 1 s old.
    out = sup.step(healthy(clock.t - 1.0))
    assert out.action is Action.LAND and Reason.POSE_LOST in out.triggers


def test_that_data_from_the_future_counts_as_stale(sup, clock):
    out = run(sup, clock, 0.04, t_pose_s=lambda t: t + 5.0)
    assert Reason.POSE_LOST in out.triggers


def test_that_the_record_is_json_with_every_reason_and_its_message(sup, clock):
    out = run(sup, clock, 0.04, battery_frac=0.2, ground_link_ok=False)
    rec = json.loads(json.dumps(out.record(), allow_nan=False))
    assert rec["action"] == "WARN"
    assert set(rec["triggers"]) == {"BATTERY_LOW", "GROUND_LINK_LOST"}
    assert Reason.BATTERY_LOW.message in rec["messages"]
    assert rec["measures"]["battery_frac"] == 0.2 and rec["measures"]["age_camera_s"] == 0.0


def test_that_config_changes_move_the_thresholds(clock):
    cfg = SafetyConfig()
    cfg = dataclasses.replace(cfg, watchdog=dataclasses.replace(cfg.watchdog,
                                                                pose_abort_s=2.0))
    sup = Supervisor(cfg)
    run(sup, clock, 0.1)
    t_last = clock.t
    assert run(sup, clock, 1.0, t_pose_s=t_last).action is Action.LIMIT


def test_that_a_ground_link_lost_for_too_long_lands(sup, clock):
    # Before, GROUND_LINK_LOST was a WARN with no time limit: an operator who could not see or
    # stop the flight for minutes was never acted on.
    out = run(sup, clock, 29.0, ground_link_ok=False)
    assert out.action is Action.WARN and Reason.GROUND_LINK_LOST_LONG not in out.triggers
    out = run(sup, clock, 1.1, ground_link_ok=False)
    assert out.action is Action.LAND and Reason.GROUND_LINK_LOST_LONG in out.triggers
    assert run(sup, clock, 2.0).action is Action.LAND  # latched until disarm


def test_that_a_short_ground_link_blip_does_not_accumulate(sup, clock):
    for _ in range(3):
        run(sup, clock, 20.0, ground_link_ok=False)
        run(sup, clock, 1.0)
    assert run(sup, clock, 0.1).action is Action.NONE


def test_that_a_suspect_pose_stream_holds_before_touchdown_only(sup, clock):
    out = run(sup, clock, 0.1, pose_suspect="out_of_order")
    assert out.action is Action.HOLD and Reason.POSE_SUSPECT in out.triggers
    assert run(sup, clock, 1.0).action is Action.NONE  # clears after clear_hold_s of calm
    other = Supervisor(SafetyConfig())
    assert run(other, clock, 0.1, pose_suspect="jump", logic_q=2).action is not Action.HOLD


def test_that_an_unknown_battery_is_said_not_silently_ignored(sup, clock):
    # Before, a NaN battery compared false with both thresholds: no trigger at all.
    out = run(sup, clock, 0.1, battery_frac=float("nan"))
    assert Reason.BATTERY_UNKNOWN in out.triggers and out.action is Action.WARN
    assert run(sup, clock, 1.0, battery_frac=0.9).action is Action.NONE


def tilt_deg(q) -> float:  # noqa: ANN001
    return math.degrees(tilt_rad(np.asarray(q, dtype=float)))


def test_that_the_first_supervised_tick_is_rate_limited_from_the_prestream(clock):
    # Before, the pre-stream bypassed the supervisor and the first tick had no previous
    # setpoint: it could jump from the hover to any command in one step.
    tilted = np.array([math.cos(0.2), math.sin(0.2), 0.0, 0.0])  # 22.9° roll
    free = Supervisor(SafetyConfig())
    out = free.step(healthy(clock.tick(), cmd_q_wxyz=tilted))
    assert Reason.RATE_LIMITED not in out.triggers  # nothing to limit from
    primed = Supervisor(SafetyConfig())
    t0 = clock.tick()
    q, thrust = primed.prime(t0, LEVEL, 0.5)
    assert np.allclose(q, LEVEL) and thrust == 0.5
    out = primed.step(healthy(t0 + 0.02, cmd_q_wxyz=tilted))
    assert Reason.RATE_LIMITED in out.triggers
    lim = SafetyConfig().limits
    # from the primed setpoint over the 20 ms since it: as far as the rate allows, no further
    assert tilt_deg(out.q_wxyz) == pytest.approx(lim.tilt_rate_max_deg_s * 0.02, rel=1e-6)


def test_that_the_prestream_goes_through_the_static_limits(clock):
    sup = Supervisor(SafetyConfig())
    flipped = np.array([math.cos(0.7), math.sin(0.7), 0.0, 0.0])  # 80°
    q, thrust = sup.prime(clock.tick(), flipped, 5.0)
    lim = SafetyConfig().limits
    assert tilt_deg(q) <= lim.tilt_max_deg + 1e-6 and thrust == lim.thrust_max_norm
    q, thrust = sup.prime(clock.tick(), [float("nan")] * 4, 0.5)
    assert np.allclose(q, LEVEL) and thrust == lim.hover_thrust_norm
    q, _ = sup.prime(clock.tick(), [0.0, 1.0, 0.0, 0.0], 0.5)  # upside down: yaw undefined
    assert tilt_deg(q) == pytest.approx(lim.tilt_max_deg) and abs(q[3]) < 1e-12  # yaw 0


def test_that_an_unconverged_estimator_holds_and_says_so(sup, clock):
    out = run(sup, clock, 0.2, estimator_converged=False)
    assert out.action is Action.HOLD and Reason.ESTIMATOR_NOT_CONVERGED in out.triggers


@pytest.mark.parametrize("follower_q, yaw", [
    (quat_from_yaw(0.7), 0.7),  # the follower's heading
    (np.array([np.nan, 0.0, 0.0, 0.0]), 0.0),  # unknown heading: north-east frame's 0
])
def test_that_a_hold_from_the_first_tick_keeps_the_follower_s_heading(follower_q, yaw):
    # No previous setpoint to keep the yaw of: the brake flies at the follower's yaw.
    sup = Supervisor(SafetyConfig())
    out = sup.step(healthy(10.0, q_wxyz=follower_q, cmd_thrust_norm=math.nan))
    assert out.source in ("hold", "land")
    assert 2 * math.atan2(out.q_wxyz[3], out.q_wxyz[0]) == pytest.approx(yaw, abs=1e-9)


def test_that_a_hold_keeps_the_yaw_of_the_last_setpoint(sup, clock):
    run(sup, clock, 0.2, cmd_q_wxyz=quat_from_yaw(0.5))
    out = run(sup, clock, 0.02, q_wxyz=quat_from_yaw(-0.4), cmd_thrust_norm=math.nan)
    assert out.source == "hold"
    assert 2 * math.atan2(out.q_wxyz[3], out.q_wxyz[0]) == pytest.approx(0.5, abs=1e-9)


def test_that_the_flown_acceleration_is_the_last_setpoint_s(sup, clock):
    # what the fence and floor checks take as the vehicle's acceleration now: the emitted
    # setpoint's thrust along R e3, minus g e3 (hover thrust ↔ g)
    assert sup._setpoint_accel() == (0.0, 0.0, 0.0)  # nothing emitted yet
    s = math.sin(0.15) / math.sqrt(2.0)  # 17° about a diagonal axis: both tilt components
    cmd = quat_multiply(np.array([math.cos(0.15), s, -s, 0.0]), quat_from_yaw(0.4))
    for thrust in (0.62, 0.41):
        out = run(sup, clock, 1.0, cmd_q_wxyz=cmd, cmd_thrust_norm=thrust)
        hover = SafetyConfig().limits.hover_thrust_norm
        want = out.thrust_norm / hover * 9.81 * quat_to_rotmat(out.q_wxyz)[:, 2]
        want[2] -= 9.81
        assert out.thrust_norm == pytest.approx(thrust)
        assert sup._setpoint_accel() == pytest.approx(tuple(want), rel=1e-9, abs=1e-12)


def test_that_a_first_tick_without_a_valid_time_lands():
    sup = Supervisor(SafetyConfig())
    out = sup.step(healthy(math.nan))
    assert out.action is Action.LAND and Reason.TIME_INVALID in out.triggers


def test_that_a_prime_without_a_valid_time_gives_no_rate_budget():
    # the primed setpoint is kept, but no time since it is known: the first tick may not move
    sup = Supervisor(SafetyConfig())
    sup.prime(math.nan, LEVEL, 0.5)
    tilted = np.array([math.cos(0.2), math.sin(0.2), 0.0, 0.0])
    out = sup.step(healthy(10.0, cmd_q_wxyz=tilted))
    assert Reason.RATE_LIMITED in out.triggers and tilt_deg(out.q_wxyz) == pytest.approx(0.0)


def test_that_a_tick_at_the_same_time_as_the_last_is_not_time_going_backwards(sup):
    sup.step(healthy(10.0))
    out = sup.step(healthy(10.0))
    assert Reason.TIME_INVALID not in out.triggers and out.action is Action.NONE
    out = sup.step(healthy(9.99))
    assert Reason.TIME_INVALID in out.triggers  # backwards


def test_that_the_decision_log_measures_what_the_tick_saw():
    sup = Supervisor(SafetyConfig())
    sup.step(healthy(10.0))
    inp = healthy(10.02, t_pose_s=10.01, t_camera_s=10.0, t_marker_s=9.98,
                  t_telemetry_s=10.015, cmd_t_s=10.0, battery_frac=0.7, logic_q=1)
    m = sup.step(inp).measures
    expected = {"age_pose_s": 0.01, "age_camera_s": 0.02, "age_marker_s": 0.04,
                "age_telemetry_s": 0.005, "age_command_s": 0.02, "dt_s": 0.02,
                "fence_inside_m": 2.0,  # (0, 0, 1.5): 2 m above the floor at −0.5
                "cmd_quat_norm": 1.0, "cmd_thrust_norm": 0.5, "deadline_misses": 0.0,
                "logic_q": 1.0, "battery_frac": 0.7}
    for key, value in expected.items():
        assert m[key] == pytest.approx(value, abs=1e-9), key
    # at rest the predicted stop point is the position; the prediction leaves the floor out:
    # 2.5 m below the 4 m ceiling
    assert m["fence_predicted_inside_m"] == pytest.approx(2.5, abs=1e-9)
    for key in ("age_attitude_s", "age_heartbeat_s", "age_flight_mode_s"):
        assert key in m


def test_that_a_non_finite_setpoint_never_leaves(monkeypatch):
    # unreachable today (inputs are sanitized); the guard holds whatever a change does
    import safety.supervisor as mod
    from safety.limits import Setpoint

    sup = Supervisor(SafetyConfig())
    real = mod.shape

    def broken(target, prev, dt, **kw):
        shaped = real(target, prev, dt, **kw)
        return dataclasses.replace(shaped, setpoint=Setpoint(math.nan, 0.0, 0.0, 0.5))

    monkeypatch.setattr(mod, "shape", broken)
    out = sup.step(healthy(10.0, cmd_q_wxyz=quat_from_yaw(0.3)))  # no previous: level hover
    hover = SafetyConfig().limits.hover_thrust_norm
    assert np.allclose(out.q_wxyz, LEVEL) and out.thrust_norm == hover
    monkeypatch.setattr(mod, "shape", real)
    kept = sup.step(healthy(10.02, cmd_q_wxyz=quat_from_yaw(0.3), cmd_thrust_norm=0.55))
    monkeypatch.setattr(mod, "shape", broken)
    out = sup.step(healthy(10.04, cmd_q_wxyz=quat_from_yaw(0.3)))  # the previous one again
    np.testing.assert_allclose(out.q_wxyz, kept.q_wxyz)
    assert out.thrust_norm == kept.thrust_norm
