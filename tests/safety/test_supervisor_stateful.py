"""Stateful test of the whole supervisor on a fake clock: faults come and go in any order.

Invariants after every tick: the command is within the limits; an abort (LAND) never
clears while armed; a fence violation stays latched until disarm; kill is final.
"""

from __future__ import annotations

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from safety.actions import Action, Operator, Reason
from safety.supervisor import Supervisor
from tests.conftest import examples
from tests.safety.helpers import healthy
from tests.safety.test_supervisor_properties import CFG, check_bounds

FAULTS = {
    "outside_fence": {"p_enu_m": np.array([3.5, 0.0, 1.0])},
    "toward_wall": {"p_enu_m": np.array([2.0, 0.0, 1.0]), "v_enu_m_s": np.array([2.0, 0, 0])},
    "nan_command": {"cmd_q_wxyz": np.array([np.nan, 0, 0, 1.0])},
    "huge_thrust": {"cmd_thrust_norm": 1e300},
    "tilted_command": {"cmd_q_wxyz": np.array([0.5, 0.5, 0.5, 0.5])},
    "no_estimator": {"estimator_converged": False},
    "ground_link_down": {"ground_link_ok": False},
    "link_down": {"link_ok": False},
    "nan_state": {"v_enu_m_s": np.array([0.0, np.inf, 0.0])},
}
STALE = ("t_pose_s", "cmd_t_s", "t_telemetry_s")


class SupervisorMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.sup = Supervisor(CFG)
        self.t = 100.0
        self.faults: set[str] = set()
        self.frozen: dict[str, float] = {}
        self.armed = True
        self.out = None
        self.prev = None
        self.armed_both = True  # armed on the last two ticks (a disarm may clear latches)
        self._armed_last = True

    def _tick(self, dt: float = 0.02, operator: Operator = Operator.NONE) -> None:
        self.t += dt
        changes: dict = {"armed": self.armed, "operator": operator}
        for f in sorted(self.faults):
            changes.update(FAULTS[f])
        changes.update(self.frozen)
        self.armed_both = self.armed and self._armed_last
        self._armed_last = self.armed
        self.prev = self.out
        self.out = self.sup.step(healthy(self.t, **changes))

    @rule(dt=st.sampled_from([0.0, 0.01, 0.02, 0.05, 0.2, 0.6]))
    def tick(self, dt: float) -> None:
        self._tick(dt)

    @rule(fault=st.sampled_from(sorted(FAULTS)))
    def inject(self, fault: str) -> None:
        self.faults.add(fault)
        self._tick()

    @precondition(lambda self: self.faults)
    @rule(i=st.integers(0, len(FAULTS) - 1))
    def remove(self, i: int) -> None:
        faults = sorted(self.faults)  # one that is there: the interesting removals
        self.faults.discard(faults[i % len(faults)])
        self._tick()

    @rule(field=st.sampled_from(STALE))
    def freeze(self, field: str) -> None:
        self.frozen.setdefault(field, self.t)
        self._tick()

    @rule()
    def unfreeze(self) -> None:
        self.frozen.clear()
        self._tick()

    @rule(op=st.sampled_from([Operator.HOLD, Operator.RESUME, Operator.LAND, Operator.KILL]))
    def operator(self, op: Operator) -> None:
        self._tick(operator=op)

    @rule()
    def disarm(self) -> None:
        self.armed = False
        self._tick()

    @rule()
    def arm(self) -> None:
        self.armed = True
        self._tick()

    @invariant()
    def command_within_limits(self) -> None:
        if self.out is not None:
            check_bounds(self.out)

    @invariant()
    def abort_never_clears_in_the_air(self) -> None:
        if self.prev is not None and self.armed_both:
            if self.prev.action >= Action.LAND:
                assert self.out.action >= Action.LAND

    @invariant()
    def fence_violation_latched_until_disarm(self) -> None:
        if self.prev is not None and self.armed_both:
            if Reason.FENCE_BREACH in self.prev.triggers:
                assert Reason.FENCE_BREACH in self.out.triggers

    @invariant()
    def kill_is_final(self) -> None:
        if self.prev is not None and self.prev.action is Action.KILL:
            assert self.out.action is Action.KILL and self.out.thrust_norm == 0.0


SupervisorMachine.TestCase.settings = settings(max_examples=examples(300), stateful_step_count=40,
                                               deadline=None)
TestSupervisorMachine = SupervisorMachine.TestCase
