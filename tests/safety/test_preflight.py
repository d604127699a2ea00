"""Pre-flight checks refuse to start, naming the check and the numbers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from safety.config import SafetyConfig
from safety.preflight import Check, PreflightInput, preflight

CFG = SafetyConfig()
CIRCLE = np.array([[math.cos(a), math.sin(a), 1.0] for a in np.linspace(0, 2 * math.pi, 50)])


def good(**changes) -> PreflightInput:
    inp = PreflightInput(start_enu_m=np.array([0.0, -1.0, 0.0]), carrier_path_enu_m=CIRCLE,
                         estimator_converged=True, link_ok=True, telemetry_age_s=0.05,
                         battery_frac=0.95, vehicle_hover_thrust_norm=0.5)
    return dataclasses.replace(inp, **changes)


def test_that_a_good_setup_passes():
    assert preflight(CFG, good()) == []


@pytest.mark.parametrize("changes, check, text", [
    ({"start_enu_m": np.array([2.9, 0.0, 0.0])}, Check.START_IN_FENCE, "the margin is 0.3"),
    ({"start_enu_m": np.array([np.nan, 0, 0])}, Check.START_IN_FENCE, "not a finite"),
    ({"carrier_path_enu_m": CIRCLE * [3.5, 1, 1]}, Check.CARRIER_PATH_IN_FENCE, "point 0"),
    ({"carrier_path_enu_m": np.zeros((0, 3))}, Check.CARRIER_PATH_IN_FENCE, "is not (N, 3)"),
    ({"vehicle_hover_thrust_norm": 0.78}, Check.LIMITS_CONSISTENT, "no altitude hold"),
    ({"vehicle_hover_thrust_norm": 0.05}, Check.LIMITS_CONSISTENT, "could not descend"),
    ({"vehicle_hover_thrust_norm": 0.65}, Check.LIMITS_CONSISTENT, "differs from"),
    ({"estimator_converged": False}, Check.ESTIMATOR_CONVERGED, "not converged"),
    ({"link_ok": False}, Check.LINK_HEALTHY, "link is down"),
    ({"telemetry_age_s": 2.0}, Check.LINK_HEALTHY, "2.000 s old"),
    ({"battery_frac": 0.4}, Check.BATTERY, "battery 40%, at least 60%"),
    ({"battery_frac": math.nan}, Check.BATTERY, "battery unknown"),
])
def test_that_each_failure_is_explained(changes, check, text):
    failures = preflight(CFG, good(**changes))
    assert [f.check for f in failures].count(check) >= 1
    assert any(text in f.explanation for f in failures if f.check is check), failures


def test_that_all_failures_are_listed_at_once():
    failures = preflight(CFG, good(link_ok=False, battery_frac=0.1, estimator_converged=False))
    assert {f.check for f in failures} == {Check.LINK_HEALTHY, Check.BATTERY,
                                           Check.ESTIMATOR_CONVERGED}
    assert all(str(f).startswith(f.check.name + ": ") for f in failures)


@pytest.mark.parametrize("start", [np.array([[0.0, -1.0, 0.0]]), [[0.0], [-1.0], [0.0]],
                                   [0, -1, 0]])
def test_that_a_start_of_any_3_element_shape_is_taken(start):
    assert preflight(CFG, good(start_enu_m=start)) == []


@pytest.mark.parametrize("changes, check", [
    ({"start_enu_m": [0.0, None, 0.0]}, Check.START_IN_FENCE),
    ({"carrier_path_enu_m": [[0.0, 0.0, 1.0], [None, 0.0, 1.0]]},
     Check.CARRIER_PATH_IN_FENCE),
    ({"carrier_path_enu_m": np.array([0.0, 0.0, 1.0])}, Check.CARRIER_PATH_IN_FENCE),
    ({"carrier_path_enu_m": np.zeros((4, 2))}, Check.CARRIER_PATH_IN_FENCE),
])
def test_that_a_malformed_position_is_refused_not_a_crash(changes, check):
    # a missing coordinate is NaN (refused), a path of the wrong shape is named as such
    assert [f.check for f in preflight(CFG, good(**changes))] == [check]


def test_that_the_explanation_gives_the_position_in_millimetres():
    failures = preflight(CFG, good(start_enu_m=np.array([2.91234, 0.0, 1.0])))
    assert "start [2.912, 0.0, 1.0] is 0.088 m inside" in failures[0].explanation
    path = CIRCLE.copy()
    path[7] = [0.0, 3.01234, 1.0]
    failures = preflight(CFG, good(carrier_path_enu_m=path))
    assert "point 7 [0.0, 3.012, 1.0] is -0.012 m inside" in failures[0].explanation


def test_that_without_the_vehicles_hover_thrust_the_configs_is_checked():
    assert preflight(CFG, good(vehicle_hover_thrust_norm=None)) == []


@pytest.mark.parametrize("hover", [0.0, 1.0, 1.5, -0.2, math.nan, math.inf])
def test_that_a_hover_thrust_outside_the_open_unit_interval_is_refused(hover):
    failures = preflight(CFG, good(vehicle_hover_thrust_norm=hover))
    assert [(f.check, f.explanation) for f in failures] == [
        (Check.LIMITS_CONSISTENT, f"vehicle hover thrust {hover!r} is not in (0, 1)")]
