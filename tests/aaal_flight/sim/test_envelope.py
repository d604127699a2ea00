"""The plant envelope: its corners, and PO, SHC and AHC landing on every one of them at the
thesis' arena speeds (0.6 and 1.0 rad/s) with the one shipped set of gains (issue 17)."""

from __future__ import annotations

import pytest

from aaal_flight.sim.envelope import NOMINAL, CornerResult, EnvelopeResult, corners
from aaal_flight.sim.runner import run_landing
from aaal_flight.sim.scenario import load_scenario, scenario_from_table
from aaal_flight.sim.tables import TABLES
from mocap.base.tomlconf import apply_overrides, read_toml

SCENARIO = TABLES[1].scenario
BASE = load_scenario(SCENARIO)
CORNERS = corners(BASE)


def test_that_the_envelope_has_every_corner_the_issue_names():
    names = [n for n, _ in CORNERS]
    assert names[0] == NOMINAL
    assert set(names) == {NOMINAL, "att_p_4", "att_p_8", "motor_20ms", "motor_80ms",
                          "delay_0ms", "delay_25ms", "mass_+25%", "mass_-25%", "hover_+15%",
                          "hover_-15%", "ekf_0ms", "ekf_30ms", "combined"}
    for name, overrides in CORNERS:
        scn = scenario_from_table(apply_overrides(read_toml(SCENARIO), list(overrides)),
                                  source=name)
        # the controller's model never learns the corner
        assert scn.controller.vehicle == BASE.controller.vehicle
    combined = dict(CORNERS)["combined"]
    scn = scenario_from_table(apply_overrides(read_toml(SCENARIO), list(combined)), "c")
    f = scn.follower
    assert (f.px4.mc_roll_p, f.thrust_tau_s, f.link.setpoint_delay_s, f.link.ekf_lag_s) == (
        4.0, 0.08, 0.025, 0.03)
    assert f.mass_kg == pytest.approx(1.25 * BASE.follower.mass_kg)


def test_that_the_worst_corner_is_the_lowest_and_nothing_landed_is_lowest_of_all():
    env = EnvelopeResult((CornerResult(NOMINAL, 2.0, 3.0), CornerResult("a", 1.5, 4.0),
                          CornerResult("b", None, None), CornerResult("c", 1.0, 5.0)))
    assert env.worst.name == "b"
    j = EnvelopeResult(env.corners[:2] + env.corners[3:]).to_json()
    assert j["envelope_worst_corner"] == "c" and j["envelope_worst_omega_rad_s"] == 1.0


# Every case lands. The last misses (SHC at 1.0 rad/s on a vehicle 15 % weaker than the
# controller believes, and on the combined corner) reached h_a 0.15–0.3 m off centre and
# committed the thesis' touchdown there (C_2 at r_m); the touchdown radius and the climb back
# to h_a (aaal_flight/core/hybrid_logic.py, position_layer.py) recentre them first.
CASES = [pytest.param(name, overrides, comp, omega, id=f"{name}-{comp}-{omega}")
         for name, overrides in CORNERS for comp in ("po", "shc", "ahc") for omega in (0.6, 1.0)]


@pytest.mark.parametrize(("name", "overrides", "comp", "omega"), CASES)
def test_that_every_compensator_lands_at_the_thesis_speeds_on_every_corner(name, overrides,
                                                                           comp, omega):
    table = apply_overrides(read_toml(SCENARIO), [
        *overrides, f'controller.compensator.kind="{comp}"', f"carrier.omega_rad_s={omega!r}"])
    r = run_landing(scenario_from_table(table, source=f"{SCENARIO} [{name}]"))
    assert r.landed, f"{name} {comp} at {omega}: {r.outcome.value}"
    assert r.touchdown_vz_m_s is not None and -r.touchdown_vz_m_s <= 0.5, r.touchdown_vz_m_s
