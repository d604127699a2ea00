"""Scenario files: the shipped ones load; bad keys and values are refused with file and key."""

from pathlib import Path

import pytest

from aaal_flight.sim.scenario import load_scenario
from mocap.base.tomlconf import ConfigError

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.name)
def test_that_every_shipped_scenario_loads(path):
    scn = load_scenario(path)
    assert scn.name == path.stem


def test_that_the_table_scenarios_use_the_benchmark_vehicle():
    for name in ("table1_ideal.toml", "table2_camera.toml"):
        scn = load_scenario(SCENARIOS / name)
        f = scn.follower
        assert (f.thrust_to_weight, f.tilt_max_deg, f.attitude_tau_s) == (2.0, 50.0, 0.1)
        assert scn.carrier.kind == "circle" and scn.carrier.radius_m == 1.0
        assert scn.physics_hz >= 500.0


def test_that_an_unknown_key_is_refused_naming_file_and_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[carrier]\nomega = 1.0\n")
    with pytest.raises(ConfigError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert str(p) in msg and "carrier.omega" in msg and "omega_rad_s" in msg


@pytest.mark.parametrize("override, key", [
    ("carrier.radius_m=-1.0", "carrier.radius_m"),
    ("physics_hz=100.0", "physics_hz"),
    ('sensing.kind="lidar"', "sensing.kind"),
    ('controller.compensator.kind="pid"', "controller.compensator.kind"),
    ("follower.tilt_max_deg=95.0", "follower.tilt_max_deg"),
    ("controller.logic.r_m_m=0.0", "controller.logic.r_m_m"),
])
def test_that_a_bad_value_is_refused_with_its_key(override, key):
    with pytest.raises(ConfigError) as exc:
        load_scenario(SCENARIOS / "quick.toml", [override])
    assert key in str(exc.value) and "quick.toml" in str(exc.value)


def test_that_a_controller_faster_than_the_physics_is_refused():
    with pytest.raises(ConfigError, match="physics_hz"):
        load_scenario(SCENARIOS / "quick.toml", ["controller.rate_hz=1000.0"])


def test_that_shc_is_given_the_circle_frequency_unless_fixed(tmp_path):
    scn = load_scenario(SCENARIOS / "table1_ideal.toml", ["carrier.omega_rad_s=2.2"])
    assert scn.controller.compensator.shc.omegas_rad_s == (2.2,)
    fixed = load_scenario(SCENARIOS / "table1_ideal.toml",
                          ["carrier.omega_rad_s=2.2",
                           "controller.compensator.shc.omegas_rad_s=[1.0]"])
    assert fixed.controller.compensator.shc.omegas_rad_s == (1.0,)


def test_that_shc_is_given_both_harmonics_of_the_figure_eight_and_the_heave_frequency():
    eight = load_scenario(SCENARIOS / "figure_eight_camera.toml", ["carrier.omega_rad_s=0.9"])
    assert eight.controller.compensator.shc.omegas_rad_s == (0.9, 1.8)  # x at ω, y at 2ω
    heave = load_scenario(SCENARIOS / "vertical_heave.toml")
    assert heave.controller.compensator.shc.omegas_rad_s == (heave.carrier.omega_rad_s,)
