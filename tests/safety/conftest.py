"""Fixtures the supervisor's test files share: a default supervisor and its fake clock."""

import pytest

from safety.config import SafetyConfig
from safety.supervisor import Supervisor
from tests.safety.helpers import FakeClock


@pytest.fixture
def sup() -> Supervisor:
    return Supervisor(SafetyConfig())


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()
