"""EstimatorConfig.feeds_forward_accel (estimation/config.py): â_t is fed forward only by an
estimator that estimates it, and only when asked (aise also by its own switch)."""

from __future__ import annotations

import pytest

from aaal_flight.estimation.aise import AISEConfig
from aaal_flight.estimation.config import EstimatorConfig


@pytest.mark.parametrize("kind, accel_ff, aise_ff, expected", [
    ("ideal", True, True, False), ("kf", True, True, False),
    ("ca", True, True, True), ("harmonic", True, True, True), ("harmonic", False, True, False),
    ("aise", True, True, True), ("aise", True, False, False), ("aise", False, True, False),
    ("ca", True, False, True),  # aise's own switch is aise's only
])
def test_that_the_feed_forward_needs_an_estimated_acceleration_and_the_switch(
        kind, accel_ff, aise_ff, expected):
    cfg = EstimatorConfig(kind=kind, accel_feedforward=accel_ff,
                          aise=AISEConfig(accel_feedforward=aise_ff))
    assert cfg.feeds_forward_accel is expected
