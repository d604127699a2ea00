"""Issue 10's camera rows: rendered frames through the app's detector, the acquisition on.

Whole simulated landings in Table 2 conditions (camera at 30 Hz, 50 ms, 640×480) at the rates
the issue asks for; the rows' settings come from the table definition itself, so the test
flies what `aaal table 2` and `bench/landing_grid.py` measure.
"""

from __future__ import annotations

import pytest

from aaal_flight.sim.runner import run_landing
from aaal_flight.sim.scenario import scenario_from_table
from aaal_flight.sim.tables import TABLES
from mocap.base.tomlconf import apply_overrides, read_toml

SPEC = TABLES[2]


def _row(label: str):
    return next(r for r in SPEC.rows if r.label == label)


def _land(label: str, omega: float, seed: int, *extra: str):
    table = apply_overrides(read_toml(SPEC.scenario),
                            [*_row(label).settings(), f"carrier.omega_rad_s={omega!r}",
                             f"seed={seed}", *extra])
    return run_landing(scenario_from_table(table, source=str(SPEC.scenario)))


# On the PX4 plant (issue 17) the rows are asked for 2.2 rad/s (issue 10 asked 2.3 / 2.4 on
# the first-order plant; at 2.3 and 2.4 one seed of four now misses: docs/benchmark.md)
@pytest.mark.parametrize(("label", "omega"), [("HARMONIC+SHC (acquisition)", 2.0),
                                              ("HARMONIC+SHC (acquisition)", 2.2),
                                              ("HARMONIC+AHC (acquisition)", 2.0),
                                              ("HARMONIC+AHC (acquisition)", 2.2)])
@pytest.mark.parametrize("seed", [1, 2])
def test_that_the_acquisition_rows_land_at_the_rates_the_issue_asks_for(label, omega, seed):
    r = _land(label, omega, seed)
    assert r.landed, f"{label} at {omega} rad/s, seed {seed}: {r.outcome.value}"
    assert r.touchdown_error_m is not None and r.touchdown_error_m <= 0.15


def test_that_the_row_settings_are_the_kinds_then_the_overrides():
    row = _row("HARMONIC+SHC (acquisition)")
    s = row.settings()
    assert s[:2] == ('controller.estimator.kind="harmonic"', 'controller.compensator.kind="shc"')
    assert "controller.acquisition.view_limit_in_sync=true" in s
    assert "controller.estimator.harmonic.lead_s=0.0" in s  # the velocity layer leads (§10)
