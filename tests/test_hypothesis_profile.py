"""The suite's hypothesis profile (tests/conftest.py): a slow machine cannot fail a test."""

from __future__ import annotations

import time

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import SPEED_CHECKS


def test_that_the_profile_has_no_deadline_and_no_speed_health_checks():
    assert settings.default.deadline is None
    assert set(SPEED_CHECKS) <= set(settings.default.suppress_health_check)


def test_that_every_run_draws_the_same_examples():
    # a verdict is the code's, not the draw's: the ci profile is derandomized (a random draw
    # once failed a CI run on an example no run before had drawn, 24 Dec 2026)
    def draws() -> list[float]:
        seen: list[float] = []

        @settings(max_examples=20, database=None)
        @given(st.floats(-1, 1))
        def check(x: float) -> None:
            seen.append(x)

        check()
        return seen

    assert draws() == draws()


def test_that_slow_example_generation_is_not_a_failure():
    # What a loaded machine looks like to hypothesis: drawing each example takes 0.15 s.
    # Without the profile this raises FailedHealthCheck (too_slow); the example count is kept.
    seen = []

    @settings(max_examples=10, database=None)
    @given(st.integers(0, 10).map(lambda x: (time.sleep(0.15), x)[1]))
    def check(x: int) -> None:
        seen.append(x)

    check()
    assert len(seen) >= 10
