"""Property tests: whatever comes in, what goes out is finite, unit and within the limits.

Each example runs two ticks of a fresh supervisor on garbage-laden inputs (NaN, Inf, huge
values, zero and non-unit quaternions, wrong shapes, times going backwards) and checks the
emitted commands with helpers independent of the supervisor's own (``mocap.base.frames``).
"""

from __future__ import annotations

import json
import math

import numpy as np
from hypothesis import event, given, settings
from hypothesis import strategies as st

from mocap.base.frames import quat_to_rotmat, tilt_rad
from safety.actions import Action, Reason
from safety.config import LimitsConfig, SafetyConfig
from safety.messages import SupervisorOutput
from safety.policy import SHAPING_ACTIONS, rules
from safety.supervisor import Supervisor
from tests.conftest import SPEED_CHECKS, examples
from tests.safety.strategies import DT, ByteDecoder, supervisor_input

CFG = SafetyConfig(limits=LimitsConfig(tilt_max_deg=30.0, coast_tilt_max_deg=20.0,
                                       thrust_min_norm=0.1, thrust_max_norm=0.85,
                                       tilt_rate_max_deg_s=200.0, yaw_rate_max_deg_s=60.0,
                                       thrust_rate_max_per_s=3.0))
RULES = rules(CFG)
EPS = 1e-9


def _action_of(reason: Reason) -> Action:
    return RULES[reason].action if reason in RULES else SHAPING_ACTIONS[reason]


def check_bounds(out: SupervisorOutput) -> None:
    q = np.asarray(out.q_wxyz)
    assert q.shape == (4,) and np.all(np.isfinite(q)), q
    assert abs(float(q @ q) - 1.0) < 1e-12, q
    lim = CFG.limits
    assert math.isfinite(out.thrust_norm)
    if out.action is Action.KILL:
        assert out.thrust_norm == 0.0
    else:
        assert lim.thrust_min_norm - EPS <= out.thrust_norm <= lim.thrust_max_norm + EPS
    assert tilt_rad(q) <= math.radians(lim.tilt_max_deg) + 1e-7
    # The action is the most severe of the reasons given for it, never a silent one.
    want = max((_action_of(r) for r in out.triggers), default=Action.NONE)
    assert out.action is want
    json.dumps(out.record(), allow_nan=False)


def _yaw(q: np.ndarray) -> float:
    return 2.0 * math.atan2(q[3], q[0])


def check_rates(a: SupervisorOutput, b: SupervisorOutput, dt: float) -> None:
    if a.action is Action.KILL or b.action is Action.KILL:
        return
    lim = CFG.limits
    za, zb = quat_to_rotmat(a.q_wxyz)[:, 2], quat_to_rotmat(b.q_wxyz)[:, 2]
    turn = math.acos(min(1.0, max(-1.0, float(za @ zb))))
    assert turn <= math.radians(lim.tilt_rate_max_deg_s) * dt + 1e-6, (turn, dt)
    dyaw = (_yaw(b.q_wxyz) - _yaw(a.q_wxyz) + math.pi) % (2 * math.pi) - math.pi
    assert abs(dyaw) <= math.radians(lim.yaw_rate_max_deg_s) * dt + 1e-6, (dyaw, dt)
    assert abs(b.thrust_norm - a.thrust_norm) <= lim.thrust_rate_max_per_s * dt + 1e-9


def run_and_check(setup_ticks: list, last) -> None:
    """Run the ticks, check every output's bounds and the last one's rates."""
    sup = Supervisor(CFG)
    outs = []
    for inp in setup_ticks:
        outs.append(sup.step(inp))
        check_bounds(outs[-1])
    out = sup.step(last)
    check_bounds(out)
    event(f"source={out.source}")  # --hypothesis-show-statistics: each path gets its share
    prev = outs[-1]
    dt = last.t_s - prev.t_s  # prev.t_s is the supervisor's last valid time
    if math.isfinite(dt) and dt >= 0.0:
        check_rates(prev, out, dt)
    else:  # time not valid: the supervisor freezes the setpoint (and holds)
        assert Reason.TIME_INVALID in out.triggers and out.t_s == prev.t_s
        if prev.action is not Action.KILL and out.action is not Action.KILL:
            assert np.allclose(prev.q_wxyz, out.q_wxyz) and prev.thrust_norm == out.thrust_norm


@settings(max_examples=examples(10_000), deadline=None, suppress_health_check=SPEED_CHECKS)
@given(st.binary(min_size=700, max_size=700), st.floats(0.0, 1e4))
def test_that_no_emitted_command_is_ever_non_finite_or_outside_the_limits(data, t0):
    dec = ByteDecoder(data)
    t, ticks = t0, []
    for _ in range(2 + dec.byte() % 3):  # 3 to 5 ticks: the state (latches, rates) matters
        ticks.append(dec.supervisor_input(t))
        t += dec.dt()
    run_and_check(ticks[:-1], ticks[-1])


@settings(max_examples=examples(1_000), deadline=None, suppress_health_check=SPEED_CHECKS)
@given(supervisor_input(100.0), DT.flatmap(lambda dt: supervisor_input(100.0 + dt)))
def test_that_structured_garbage_never_leaves_the_limits_either(first, second):
    # The same property with one hypothesis strategy per field: slower, so fewer examples,
    # but every field shrinks on its own when it fails.
    run_and_check([first], second)
