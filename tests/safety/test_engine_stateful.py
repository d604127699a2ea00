"""Stateful tests of the failsafe engine on a fake clock (hypothesis RuleBasedStateMachine).

The machine drives the engine with conditions switching on and off, time advancing in
steps, disarm/arm and operator resume, and compares every tick with a reference model
written as an explicit per-trigger state chart (idle → pending → active → clearing).
Invariants: the most severe active trigger's action wins; a latched trigger stays active
while armed; a WHEN_FALSE trigger clears only after its clear time; kill is final.
"""

from __future__ import annotations

import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from safety.actions import Action
from safety.engine import Clear, Engine, Rule
from tests.conftest import examples

RULES: dict[str, Rule] = {
    "warn": Rule(Action.WARN, Clear.WHEN_FALSE, clear_after_s=0.3),
    "limit": Rule(Action.LIMIT, Clear.WHEN_FALSE),
    "hold": Rule(Action.HOLD, Clear.WHEN_FALSE, activate_after_s=0.2, clear_after_s=0.5),
    "operator_hold": Rule(Action.HOLD, Clear.ON_RESUME),
    "land": Rule(Action.LAND, Clear.ON_DISARM),
    "kill": Rule(Action.KILL, Clear.NEVER, activate_after_s=0.1),
}
NAMES = st.sampled_from(sorted(RULES))


class _Model:
    """One trigger as a state chart; kept apart from the engine's own bookkeeping."""

    def __init__(self, rule: Rule) -> None:
        self.rule = rule
        self.state = "idle"  # idle | pending | active | clearing
        self.since = 0.0

    @property
    def active(self) -> bool:
        return self.state in ("active", "clearing")

    def tick(self, t: float, on: bool, armed: bool, resume: bool) -> None:
        r = self.rule
        if self.state == "idle" and on:
            self.state, self.since = "pending", t
        elif self.state == "pending" and not on:
            self.state = "idle"
        elif self.state == "clearing" and on:
            self.state = "active"
        elif self.state == "active" and not on:
            self.state, self.since = "clearing", t
        if self.state == "pending" and t - self.since >= r.activate_after_s:
            self.state = "active"
        if self.state == "clearing":
            done = {Clear.WHEN_FALSE: t - self.since >= r.clear_after_s,
                    Clear.ON_DISARM: not armed,
                    Clear.ON_RESUME: resume or not armed,
                    Clear.NEVER: False}[r.clear]
            if done:
                self.state = "idle"


class EngineMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.engine = Engine(RULES)
        self.models = {k: _Model(r) for k, r in RULES.items()}
        self.t = 0.0
        self.on: set[str] = set()
        self.armed = True
        self.result = self.engine.update(self.t, self.on, armed=self.armed)
        self.prev_active: set[str] = set()
        self.false_since: dict[str, float] = {}
        self.killed = False
        self.resumed = False

    def _tick(self, resume: bool = False) -> None:
        self.prev_active = set(self.result.active)
        self.prev_armed = self.armed
        for k, m in self.models.items():
            m.tick(self.t, k in self.on, self.armed, resume)
        for k in RULES:
            if k in self.on:
                self.false_since.pop(k, None)
            else:
                self.false_since.setdefault(k, self.t)
        self.resumed = resume
        self.result = self.engine.update(self.t, self.on, armed=self.armed, resume=resume)

    @rule(name=NAMES)
    def condition_on(self, name: str) -> None:
        self.on.add(name)
        self._tick()

    @rule(name=NAMES)
    def condition_off(self, name: str) -> None:
        self.on.discard(name)
        self._tick()

    @rule(dt=st.sampled_from([0.0, 0.01, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0]))
    def advance(self, dt: float) -> None:
        self.t += dt  # the fake clock: the engine never reads one
        self._tick()

    @rule()
    def disarm(self) -> None:
        self.armed = False
        self._tick()

    @rule()
    def arm(self) -> None:
        self.armed = True
        self._tick()

    @precondition(lambda self: self.armed)
    @rule()
    def operator_resume(self) -> None:
        self._tick(resume=True)

    @invariant()
    def matches_the_model(self) -> None:
        want = tuple(k for k in RULES if self.models[k].active)
        assert self.result.active == want

    @invariant()
    def most_severe_active_action_wins(self) -> None:
        want = max((RULES[k].action for k in self.result.active), default=Action.NONE)
        assert self.result.action is want

    @invariant()
    def kill_is_final(self) -> None:
        if self.killed:
            assert self.result.action is Action.KILL and "kill" in self.result.active
        self.killed = self.killed or self.result.action is Action.KILL

    @invariant()
    def latched_land_stays_while_armed(self) -> None:
        if "land" in self.prev_active and self.armed and self.prev_armed:
            assert "land" in self.result.active

    @invariant()
    def operator_hold_clears_only_on_resume_or_disarm(self) -> None:
        if "operator_hold" in self.prev_active and "operator_hold" not in self.result.active:
            assert self.resumed or not self.armed

    @invariant()
    def recoverable_triggers_clear_only_after_their_clear_time(self) -> None:
        for k in ("warn", "hold"):
            if k in self.prev_active and k not in self.result.active:
                assert self.t - self.false_since[k] >= RULES[k].clear_after_s

    @invariant()
    def cleared_and_activated_are_consistent(self) -> None:
        now = set(self.result.active)
        assert set(self.result.activated) == now - self.prev_active
        assert set(self.result.cleared) == self.prev_active - now


EngineMachine.TestCase.settings = settings(max_examples=examples(300), stateful_step_count=40,
                                           deadline=None)
TestEngineMachine = EngineMachine.TestCase


def test_that_a_kill_rule_must_be_final_and_a_final_rule_must_kill():
    with pytest.raises(ValueError, match="kill is final"):
        Rule(Action.KILL, Clear.ON_DISARM)
    with pytest.raises(ValueError, match="kill is final"):
        Rule(Action.LAND, Clear.NEVER)


def test_that_a_negative_delay_is_refused():
    with pytest.raises(ValueError, match="delays must be >= 0"):
        Rule(Action.HOLD, Clear.WHEN_FALSE, clear_after_s=-1.0)
