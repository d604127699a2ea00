"""The failsafe engine (safety/engine.py) on single rules: what clears a latched trigger, and
the tick the result belongs to. The rule-set properties are in test_engine_stateful.py."""

from __future__ import annotations

from safety.actions import Action
from safety.engine import Clear, Engine, Rule


def test_that_an_operator_hold_clears_only_on_resume_or_disarm():
    eng = Engine({"op": Rule(Action.HOLD, Clear.ON_RESUME)})
    assert eng.update(0.0, {"op"}, armed=True).action is Action.HOLD
    for t in (0.1, 5.0, 60.0):  # the condition gone: still held, without a resume
        out = eng.update(t, set(), armed=True)
        assert out.action is Action.HOLD and out.active == ("op",)
    out = eng.update(60.1, set(), armed=True, resume=True)
    assert out.action is Action.NONE and out.cleared == ("op",)
    eng.update(61.0, {"op"}, armed=True)
    out = eng.update(61.1, set(), armed=False)  # disarm clears it too
    assert out.action is Action.NONE and out.cleared == ("op",)


def test_that_the_result_is_stamped_with_its_tick():
    eng = Engine({"c": Rule(Action.WARN, Clear.WHEN_FALSE)})
    for t in (0.0, 0.02, 1.5):
        assert eng.update(t, {"c"}, armed=True).t_s == t
