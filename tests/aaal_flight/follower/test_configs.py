"""Every shipped flight configuration loads (and so keeps loading as the code changes)."""

from pathlib import Path

import pytest

from aaal_flight.follower.config import load_flight_config

CONFIGS = sorted(Path("configs").glob("*.toml"))


def test_that_configs_are_shipped():
    assert {p.name for p in CONFIGS} >= {"dry_run.toml", "arena_mocap.toml", "camera_only.toml"}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_that_a_shipped_config_loads(path):
    cfg = load_flight_config(path)
    assert cfg.source in ("mocap", "camera")


def test_that_a_controller_planning_beyond_the_supervisor_is_refused():
    from mocap.base.tomlconf import ConfigError
    with pytest.raises(ConfigError, match="tilt_max_deg .* must not exceed safety.limits"):
        load_flight_config("configs/dry_run.toml", ["safety.limits.tilt_max_deg=30.0"])
    with pytest.raises(ConfigError, match="thrust_max_norm .* must not exceed"):
        load_flight_config("configs/dry_run.toml", ["controller.vehicle.thrust_max_norm=1.0"])


def test_that_the_camera_config_flies_the_benchmarks_best_camera_row():
    from aaal_flight.sim.tables import TABLES

    row = next(r for r in TABLES[2].rows if r.label == "HARMONIC+AHC (acquisition)")
    cfg = load_flight_config("configs/camera_only.toml").controller
    for setting in row.settings():  # controller.<section>....=<value>
        key, value = setting.split("=", 1)
        got = cfg
        for part in key.split(".")[1:]:
            got = getattr(got, part)
        assert str(got).lower() == value.strip('"').lower(), key
    # and the gains are the shipped defaults (docs/control.md §10): none set in the file
    assert cfg.velocity == load_flight_config("configs/dry_run.toml").controller.velocity
