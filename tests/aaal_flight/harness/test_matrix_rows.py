"""The CI subset of the fault matrix: real stub process, real MAVLink relay, real MAVSDK,
real Zenoh, the app in its own process (one row per injection mechanism, ~25 s each)."""

from __future__ import annotations

import pytest

from aaal_flight.harness.faults.catalogue import CI_ROWS, FAULTS_BY_NAME
from aaal_flight.harness.faults.runner import MatrixOptions, run_row


@pytest.mark.slow
@pytest.mark.parametrize(("fault", "q"), CI_ROWS, ids=[f"{f}-q{q}" for f, q in CI_ROWS])
async def test_that_the_fault_leads_to_its_action_in_time(fault, q, tmp_path):
    spec = FAULTS_BY_NAME[fault]
    row = await run_row(spec, q, MatrixOptions(log_dir=str(tmp_path)))
    assert row.reaction_time_s is not None, row.problems
    assert row.observed_action in spec.accept, row.observations
    late_s = row.stub_dropped_s if row.observed_action.startswith("px4:") else 0.0
    assert row.reaction_time_s <= spec.bound_s + late_s, (row.observations, late_s)
    assert row.end_state in spec.end_states, row.problems
    assert row.log_complete, row.problems
    assert row.passed, row.problems


# Issue 18's rows near the ground and when the app fails for good (q = 1: the approach, where
# each matters most); not in the CI subset of one row per mechanism, and deselected by default
# (marker `matrix`: `pytest -m matrix` runs them): with them the suite came within a minute of
# CI's 20 (1120 s of pytest here on 17 Dec). `aaal faults` flies them with every other row.
ISSUE18_ROWS = (("descent_to_floor", 1), ("loop_frozen_long", 1), ("mocap_spoof_drag", 1))


@pytest.mark.slow
@pytest.mark.matrix
@pytest.mark.parametrize(("fault", "q"), ISSUE18_ROWS, ids=[f"{f}-q{q}" for f, q in ISSUE18_ROWS])
async def test_that_the_ground_and_freeze_rows_pass(fault, q, tmp_path):
    spec = FAULTS_BY_NAME[fault]
    row = await run_row(spec, q, MatrixOptions(log_dir=str(tmp_path)))
    assert row.observed_action in spec.accept, row.observations
    assert row.reaction_time_s is not None and row.reaction_time_s <= spec.bound_s, \
        row.observations
    assert not any(p.startswith("stub:") for p in row.problems), row.problems  # no crash
    assert row.passed, row.problems
