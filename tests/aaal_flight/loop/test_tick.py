"""The closed-loop tick's own rules: operator commands, when the supervisor engages."""

from __future__ import annotations

import math

import numpy as np

from aaal_flight.core.config import ControllerConfig
from aaal_flight.core.types import FollowerState, TargetMeasurement
from aaal_flight.loop.build import make_controller
from aaal_flight.loop.messages import LinkStatus, SourceStatus, TickInput
from aaal_flight.loop.tick import OPERATOR_COMMANDS, ClosedLoop, operator_of
from safety.actions import Action, Operator, Reason
from safety.config import SafetyConfig
from safety.supervisor import Supervisor

Q_LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def test_that_the_most_severe_operator_command_of_a_tick_wins():
    assert operator_of(["resume", "hold"]) is Operator.HOLD
    assert operator_of(["hold", "kill", "land"]) is Operator.KILL
    assert operator_of(["abort", "start_landing"]) is Operator.LAND
    assert operator_of(["no-such-command"]) is operator_of([]) is Operator.NONE
    assert set(OPERATOR_COMMANDS) == {"hold", "resume", "start_landing", "abort", "land",
                                      "disarm", "kill"}


def test_that_disarm_lands_in_the_air_and_disarms_on_the_ground():
    # Before, disarm was a KILL everywhere: one message with no token cut the motors in the air.
    assert operator_of(["disarm"]) is Operator.LAND
    assert operator_of(["disarm"], in_air=True) is Operator.LAND
    assert operator_of(["disarm"], in_air=False) is Operator.KILL
    assert operator_of(["kill"], in_air=True) is Operator.KILL


def tick_at(t: float, meas: bool, **kw) -> TickInput:
    f = FollowerState(t, np.array([0.0, 0.0, 1.0]), np.zeros(3), Q_LEVEL)
    m = (TargetMeasurement(t, np.zeros(3)),) if meas else ()
    return TickInput(t_s=t, follower=f, source=SourceStatus(t_pose_s=t if meas else None),
                     link=LinkStatus.fresh(t), measurements=m, **kw)


def kf_loop() -> ClosedLoop:
    cfg = ControllerConfig()  # the KF needs a few updates to converge
    return ClosedLoop(make_controller(cfg), Supervisor(SafetyConfig()))


def test_that_without_a_landing_start_the_supervisor_engages_once_the_estimator_converged():
    loop = kf_loop()
    first = loop.step(tick_at(0.0, meas=False))
    assert first.supervisor is None and first.setpoint is not None  # hover passes
    t, engaged_at = 0.0, None
    while engaged_at is None and t < 2.0:
        t += 0.02
        if loop.step(tick_at(t, meas=True)).supervisor is not None:
            engaged_at = t
    assert engaged_at is not None and loop.controller.estimator.converged
    # engaged for good, the landing timeout counted from there
    assert loop.step(tick_at(t + 0.02, meas=False)).supervisor is not None


def test_that_a_landing_start_engages_the_supervisor_at_once():
    loop = kf_loop()
    out = loop.step(tick_at(0.0, meas=True, t_landing_start_s=0.0))
    assert out.supervisor is not None
    assert Reason.ESTIMATOR_NOT_CONVERGED in out.supervisor.triggers
    assert out.action is Action.HOLD


def test_that_a_land_or_kill_withholds_the_setpoint():
    loop = kf_loop()
    out = loop.step(tick_at(0.0, meas=True, t_landing_start_s=0.0,
                            operator_commands=("kill",)))
    assert out.operator is Operator.KILL and out.action is Action.KILL
    assert out.setpoint is None


def test_that_a_disarm_in_the_air_lands_through_the_tick():
    loop = kf_loop()
    out = loop.step(tick_at(0.0, meas=True, t_landing_start_s=0.0,
                            operator_commands=("disarm",)))
    assert out.operator is Operator.LAND and out.action is Action.LAND


def test_that_a_suspect_mocap_stream_reaches_the_supervisor_and_holds():
    from aaal_flight.edges.pose_sources import MocapStatus
    loop = kf_loop()
    t = 0.0
    for _ in range(60):  # converge on clean data
        t += 0.02
        loop.step(tick_at(t, meas=True, t_landing_start_s=0.0))
    f = FollowerState(t, np.array([0.0, 0.0, 1.0]), np.zeros(3), Q_LEVEL)
    out = loop.step(TickInput(t_s=t + 0.02, follower=f,
                              source=MocapStatus(t_pose_s=t, mocap_suspect="out_of_order"),
                              link=LinkStatus.fresh(t + 0.02),
                              measurements=(TargetMeasurement(t, np.zeros(3)),),
                              t_landing_start_s=0.0))
    assert Reason.POSE_SUSPECT in out.supervisor.triggers and out.action is Action.HOLD


def near_pad_loop(vz_m_s: float) -> tuple[ClosedLoop, list]:
    """A converged loop at q = 1 over a pad at z = 1 m, then the follower 0.1 m above it
    (inside h_a) descending at ``vz_m_s``: the tick that would start the blind touchdown."""
    loop = kf_loop()
    pad = np.array([0.0, 0.0, 1.0])
    outs, t = [], 0.0

    def at(t: float, z: float, vz: float) -> TickInput:
        f = FollowerState(t, np.array([0.0, 0.0, z]), np.array([0.0, 0.0, vz]), Q_LEVEL)
        return TickInput(t_s=t, follower=f, source=SourceStatus(t_pose_s=t),
                         link=LinkStatus.fresh(t, battery_frac=0.9),
                         measurements=(TargetMeasurement(t, pad.copy()),),
                         t_landing_start_s=0.0)
    while t < 1.5:  # converge at 0.6 m above the pad: q = 1
        outs.append(loop.step(at(t, 1.6, 0.0)))
        t += 0.02
    assert outs[-1].record.q == 1 and outs[-1].action < Action.HOLD
    outs.append(loop.step(at(t, 1.1, vz_m_s)))
    return loop, outs


def test_that_the_blind_touchdown_starts_only_close_over_the_pad_and_slow():
    # Before, q = 2 (0.6 × hover thrust, pose watchdogs off) started on the logic's gap alone,
    # whatever the closing speed.
    _, outs = near_pad_loop(-0.3)
    assert outs[-1].record.q == 2 and outs[-1].touchdown
    loop, outs = near_pad_loop(-1.5)
    last = outs[-1]
    assert last.record.q == 1 and not last.touchdown and loop.controller.touchdown_deferred
    assert Reason.TOUCHDOWN_BLOCKED in last.supervisor.triggers
    # deferred, the logic stops descending: the vertical part of γ_q is zero
    assert last.record.gamma_q[2] == 0.0


def test_that_a_kill_for_attitude_failure_needs_the_followers_own_mocap_to_agree():
    # Before, the vehicle's attitude telemetry alone killed the motors: an 80° stream sent as
    # system 1 / component 1 from another process did it in the dry run.
    flipped = np.array([math.cos(0.7), math.sin(0.7), 0.0, 0.0])  # 80° of roll

    def fly(own_q: np.ndarray) -> Action:
        loop, t, out = kf_loop(), 0.0, None
        for _ in range(60):
            t += 0.02
            loop.step(tick_at(t, meas=True, t_landing_start_s=0.0))
        for _ in range(30):  # 0.6 s > attitude_failure_s; hovering: no fall to corroborate
            t += 0.02
            f = FollowerState(t, np.array([0.0, 0.0, 1.0]), np.zeros(3), flipped)
            out = loop.step(TickInput(t_s=t, follower=f, source=SourceStatus(t_pose_s=t),
                                      link=LinkStatus.fresh(t),
                                      measurements=(TargetMeasurement(t, np.zeros(3)),),
                                      t_landing_start_s=0.0, own_mocap=(t, own_q)))
        return out.action

    assert fly(Q_LEVEL) is Action.LAND  # the mocap sees a level follower: a spoof, land
    assert fly(flipped) is Action.KILL  # two independent sources agree: kill
