"""The suite's hypothesis profile (tests/conftest.py): a slow machine cannot fail a test."""

from __future__ import annotations

import time

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import SPEED_CHECKS


def test_that_the_profile_has_no_deadline_and_no_speed_health_checks():
    assert settings.default.deadline is None
    assert set(SPEED_CHECKS) <= set(settings.default.suppress_health_check)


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
