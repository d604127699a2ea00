"""The velocity loop's margins on the nominal PX4 plant at the shipped gains (issue 17,
docs/control.md §10): the loop broken at u_a and measured in closed loop by
aaal_flight/sim/margins.py, at frequencies around the gain crossover only (the full Bode
sweep is bench/margins.py). Targets: phase margin ≥ 45°, delay margin ≥ 60 ms."""

from __future__ import annotations

import numpy as np
import pytest

from aaal_flight.sim.margins import margins, measure_margins
from aaal_flight.sim.scenario import load_scenario
from aaal_flight.sim.tables import TABLES

BASE = load_scenario(TABLES[1].scenario)
# the crossovers of the shipped design sit at 6–9.2 rad/s (bench/margins.py)
AROUND_CROSSOVER = list(np.geomspace(4.0, 12.0, 7))


@pytest.mark.parametrize(("comp", "omega"), [("po", 1.0), ("shc", 1.0), ("shc", 3.0),
                                             ("ahc", 1.0), ("ahc", 3.0)])
def test_that_the_shipped_gains_keep_the_phase_and_delay_margins(comp, omega):
    m = measure_margins(BASE, comp, omega, freqs=AROUND_CROSSOVER)
    assert m.crossover_rad_s is not None, m.to_json()
    assert m.phase_margin_deg >= 45.0, (comp, omega, m.phase_margin_deg, m.crossover_rad_s)
    assert m.delay_margin_s >= 0.060, (comp, omega, m.delay_margin_s)


def test_that_the_smallest_margin_over_the_crossovers_counts():
    # |L| falls through 1 twice; the second crossover has the smaller margin and counts
    w = [1.0, 2.0, 4.0, 8.0]
    loop = [2.0 * np.exp(-1j * np.radians(100)), 0.5 * np.exp(-1j * np.radians(120)),
            2.0 * np.exp(-1j * np.radians(130)), 0.5 * np.exp(-1j * np.radians(160))]
    m = margins(w, loop)
    assert m.phase_margin_deg == pytest.approx(35.0)
    assert m.crossover_rad_s == pytest.approx(np.sqrt(32.0))
    assert m.delay_margin_s == pytest.approx(np.radians(35.0) / np.sqrt(32.0))


@pytest.mark.parametrize(("comp", "omega"), [("po", 1.0), ("shc", 1.0)])
def test_that_the_vertical_loop_is_measured_apart_and_keeps_its_margin(comp, omega):
    # broken at u_a_z the loop has no attitude loop in it: a crossover of 4.4–4.6 rad/s
    # (bench/margins.py --axis z), not the horizontal 6–6.3
    m = measure_margins(BASE, comp, omega, freqs=list(np.geomspace(2.5, 8.0, 6)), axis=2)
    assert m.crossover_rad_s is not None and 3.5 < m.crossover_rad_s < 5.5, m.to_json()
    assert m.phase_margin_deg >= 45.0 and m.delay_margin_s >= 0.060, m.to_json()
