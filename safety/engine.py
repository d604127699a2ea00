"""A small failsafe engine: ordered actions, activation delays, latching, clear conditions.

Modelled on PX4's ``failsafe/framework``: the engine knows nothing of geofences or
watchdogs. It is given, per tick, the time and the set of trigger conditions that hold; a
:class:`Rule` per trigger (from :mod:`safety.policy`) says which action it asks for, how
long the condition must hold before it activates, and what clears it. The action is the most
severe among the active triggers. A trigger whose action is :attr:`Action.KILL` is final:
once active it never clears, so the engine never leaves KILL.
"""

from __future__ import annotations

import enum
from collections.abc import Collection, Hashable, Mapping
from dataclasses import dataclass

from safety.actions import Action


class Clear(enum.Enum):
    """When an active trigger clears."""

    WHEN_FALSE = "condition false for clear_after_s"
    ON_RESUME = "operator resume (or disarm)"
    ON_DISARM = "disarm (latched while armed)"
    NEVER = "never (final)"


@dataclass(frozen=True)
class Rule:
    """What one trigger does: its action, activation delay and clear condition."""

    action: Action
    clear: Clear
    activate_after_s: float = 0.0  # the condition must hold this long (hysteresis)
    clear_after_s: float = 0.0  # WHEN_FALSE only: false this long before it clears

    def __post_init__(self) -> None:
        if (self.action is Action.KILL) != (self.clear is Clear.NEVER):
            raise ValueError(f"kill is final: a rule with action {self.action.name} cannot "
                             f"have clear {self.clear.name} (KILL goes with NEVER only)")
        if not (self.activate_after_s >= 0.0 and self.clear_after_s >= 0.0):
            raise ValueError(f"delays must be >= 0 s, got activate_after_s="
                             f"{self.activate_after_s}, clear_after_s={self.clear_after_s}")


@dataclass(frozen=True)
class EngineResult:
    """The engine's decision at one tick."""

    t_s: float
    action: Action
    active: tuple[Hashable, ...]  # in rule order
    activated: tuple[Hashable, ...]  # became active this tick
    cleared: tuple[Hashable, ...]  # cleared this tick


class _TriggerState:
    __slots__ = ("active", "true_since_s", "false_since_s")

    def __init__(self) -> None:
        self.active = False
        self.true_since_s: float | None = None
        self.false_since_s: float | None = None


class Engine:
    """Per-trigger state and the severity ordering; time is an argument, never read."""

    def __init__(self, rules: Mapping[Hashable, Rule]) -> None:
        self._rules = tuple(rules.items())
        self._state = {key: _TriggerState() for key, _ in self._rules}

    @property
    def rules(self) -> dict[Hashable, Rule]:
        return dict(self._rules)

    def update(self, t_s: float, conditions: Collection[Hashable], *, armed: bool,
               resume: bool = False) -> EngineResult:
        """Advance to ``t_s`` (non-decreasing, finite) with the conditions that hold now.

        ``armed`` False clears the latched (ON_DISARM, ON_RESUME) triggers whose condition no
        longer holds; ``resume`` clears the ON_RESUME ones. Conditions not named in the rules
        are ignored.
        """
        action = Action.NONE
        active: list[Hashable] = []
        activated: list[Hashable] = []
        cleared: list[Hashable] = []
        for key, rule in self._rules:
            st = self._state[key]
            if key in conditions:
                st.false_since_s = None
                if st.true_since_s is None:
                    st.true_since_s = t_s
                if not st.active and t_s - st.true_since_s >= rule.activate_after_s:
                    st.active = True
                    activated.append(key)
            else:
                st.true_since_s = None
                if st.active:
                    if st.false_since_s is None:
                        st.false_since_s = t_s
                    clear = rule.clear
                    if ((clear is Clear.WHEN_FALSE
                         and t_s - st.false_since_s >= rule.clear_after_s)
                            or (clear is Clear.ON_DISARM and not armed)
                            or (clear is Clear.ON_RESUME and (resume or not armed))):
                        st.active = False
                        st.false_since_s = None
                        cleared.append(key)
            if st.active:
                active.append(key)
                if rule.action > action:
                    action = rule.action
        return EngineResult(t_s, action, tuple(active), tuple(activated), tuple(cleared))
