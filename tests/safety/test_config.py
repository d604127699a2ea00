"""The [safety] config loads through mocap.base.tomlconf, refuses bad keys, values and
contradictions, and declares its bounds with the same keys as mocap.base.tomlconf.bounds()."""

from __future__ import annotations

import dataclasses
import math
import typing

import pytest

from mocap.base.tomlconf import ConfigError, bounds, build
from safety import config as sc

SECTIONS = [sc.FenceConfig, sc.LimitsConfig, sc.WatchdogConfig, sc.AbortConfig,
            sc.FallbackConfig, sc.PreflightConfig]


def test_that_the_defaults_build():
    cfg = build(sc.SafetyConfig, {})
    assert cfg == sc.SafetyConfig()


def test_that_values_load_from_a_table():
    cfg = build(sc.SafetyConfig, {"fence": {"shape": "cylinder", "radius_m": 4.0},
                                  "limits": {"tilt_max_deg": 30.0}})
    assert cfg.fence.shape == "cylinder" and cfg.limits.tilt_max_deg == 30.0


@pytest.mark.parametrize("table, key, expected", [
    ({"fence": {"radius": 3.0}}, "fence.radius", "unknown key"),
    ({"bogus": {}}, "bogus", "unknown key"),
    ({"limits": {"tilt_max_deg": 95.0}}, "limits.tilt_max_deg", "out of range"),
    ({"limits": {"thrust_max_norm": 1.5}}, "limits.thrust_max_norm", "out of range"),
    ({"fence": {"shape": "sphere"}}, "fence.shape", "expected one of"),
    ({"watchdog": {"deadline_misses": 0}}, "watchdog.deadline_misses", "out of range"),
    ({"fence": {"brake_accel_m_s2": 0.0}}, "fence.brake_accel_m_s2", "out of range"),
])
def test_that_bad_keys_and_values_are_refused_with_the_key(table, key, expected):
    with pytest.raises(ConfigError) as exc:
        build(sc.SafetyConfig, table, source="safety.toml")
    assert exc.value.key == key and expected in exc.value.problem
    assert str(exc.value).startswith("safety.toml: ")


@pytest.mark.parametrize("table, expected", [
    ({"limits": {"thrust_min_norm": 0.6}}, "thrust_min_norm (0.6) < hover_thrust_norm"),
    ({"limits": {"coast_tilt_max_deg": 40.0}}, "coast_tilt_max_deg (40) must not exceed"),
    ({"watchdog": {"pose_coast_s": 1.0}}, "pose_coast_s (1 s) must be shorter than"),
    ({"watchdog": {"command_frozen_s": 0.05}}, "command_stale_s"),
    ({"fence": {"x_min_m": 2.8}}, "x_max_m - x_min_m (0.2 m) must exceed"),
    ({"fence": {"ceiling_m": -0.2}}, "ceiling_m - floor_m"),
    ({"abort": {"battery_land_frac": 0.5}}, "battery_land_frac (0.5) must not exceed"),
    ({"fallback": {"hold_tilt_max_deg": 50.0}}, "hold_tilt_max_deg (50) must not exceed"),
    ({"fence": {"brake_accel_m_s2": 5.0}}, "exceeds what fallback.hold_tilt_max_deg"),
])
def test_that_contradictions_are_refused_with_the_numbers(table, expected):
    with pytest.raises(ConfigError) as exc:
        build(sc.SafetyConfig, table, source="safety.toml")
    assert expected in str(exc.value)


@pytest.mark.parametrize("section", SECTIONS)
def test_that_every_number_declares_bounds_like_tomlconf(section):
    hints = typing.get_type_hints(section)
    for f in dataclasses.fields(section):
        if hints[f.name] in (int, float):
            assert set(f.metadata) == set(bounds(0.0, 1.0)), f.name
            assert f.metadata["lo"] is not None or f.metadata["hi"] is not None, f.name


@pytest.mark.parametrize("section", SECTIONS)
def test_that_every_section_is_frozen(section):
    obj = section()
    name = dataclasses.fields(section)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(obj, name, getattr(obj, name))


@pytest.mark.parametrize("section", ["fence", "limits", "watchdog", "abort", "fallback",
                                     "preflight"])
def test_that_every_section_refuses_an_unknown_key(section):
    with pytest.raises(ConfigError) as exc:
        build(sc.SafetyConfig, {section: {"no_such_key_s": 1.0}}, source="safety.toml")
    assert exc.value.key == f"{section}.no_such_key_s"


# Every contradiction at its exact bound (binary fractions, so the bound is hit to the bit):
# "must exceed" / "shorter than" refuse the equality, "must not exceed" / "not be below" take
# it; each refusal names its section and the numbers.
_R = dataclasses.replace
_BOX = dict(x_min_m=-0.25, x_max_m=0.25, y_min_m=-1.0, y_max_m=1.0, floor_m=0.5,
            ceiling_m=2.0, margin_m=0.25)


@pytest.mark.parametrize("make, message", [
    (lambda: sc.FenceConfig(**_BOX),
     "fence: x_max_m - x_min_m (0.5 m) must exceed 2·margin_m (0.5 m)"),
    (lambda: sc.FenceConfig(**{**_BOX, "x_max_m": 1.0, "y_min_m": 0.5}),
     "fence: y_max_m - y_min_m (0.5 m) must exceed 2·margin_m (0.5 m)"),
    (lambda: sc.FenceConfig(**{**_BOX, "x_max_m": 1.0, "ceiling_m": 1.0}),
     "fence: ceiling_m - floor_m (0.5 m) must exceed 2·margin_m (0.5 m)"),
    (lambda: sc.FenceConfig(**{**_BOX, "y_min_m": 0.5, "ceiling_m": 1.0}),
     "fence: x_max_m - x_min_m (0.5 m) must exceed 2·margin_m (0.5 m); y_max_m - y_min_m "
     "(0.5 m) must exceed 2·margin_m (0.5 m); ceiling_m - floor_m (0.5 m) must exceed "
     "2·margin_m (0.5 m)"),
    (lambda: sc.FenceConfig(shape="cylinder", radius_m=0.25, margin_m=0.25),
     "fence: radius_m (0.25) must exceed margin_m (0.25)"),
    (lambda: _R(sc.LimitsConfig(), thrust_min_norm=0.5),
     "limits: need thrust_min_norm (0.5) < hover_thrust_norm (0.5) < thrust_max_norm (0.9)"),
    (lambda: _R(sc.LimitsConfig(), thrust_max_norm=0.5),
     "limits: need thrust_min_norm (0.08) < hover_thrust_norm (0.5) < thrust_max_norm (0.5)"),
    (lambda: _R(sc.WatchdogConfig(), pose_coast_s=0.5),
     "watchdog: pose_coast_s (0.5 s) must be shorter than pose_abort_s (0.5 s)"),
    (lambda: _R(sc.AbortConfig(), battery_land_frac=0.375, battery_warn_frac=0.25),
     "abort: battery_land_frac (0.375) must not exceed battery_warn_frac (0.25)"),
    (lambda: _R(sc.FloorConfig(), descent_max_m_s=0.75, contact_speed_max_m_s=1.0),
     "floor: descent_max_m_s (0.75) must not be below contact_speed_max_m_s (1)"),
    (lambda: sc.SafetyConfig(fallback=_R(sc.FallbackConfig(), hold_tilt_max_deg=36.0)),
     "safety: fallback.hold_tilt_max_deg (36) must not exceed limits.tilt_max_deg (35)"),
])
def test_that_each_contradiction_is_refused_at_its_bound_naming_section_and_numbers(make,
                                                                                     message):
    with pytest.raises(ValueError) as exc:
        make()
    assert str(exc.value) == message


def test_that_the_bounds_that_may_be_met_are_taken():
    sc.FenceConfig(**{**_BOX, "x_max_m": 0.375})  # 0.625 m > 2·margin
    sc.FenceConfig(**{**_BOX, "x_max_m": 1.0, "y_min_m": 0.375})
    sc.FenceConfig(**{**_BOX, "x_max_m": 1.0, "ceiling_m": 1.125})
    sc.FenceConfig(shape="cylinder", radius_m=0.375, margin_m=0.25)
    _R(sc.LimitsConfig(), coast_tilt_max_deg=35.0)  # equal to tilt_max_deg
    _R(sc.AbortConfig(), battery_land_frac=0.25, battery_warn_frac=0.25)
    _R(sc.FloorConfig(), descent_max_m_s=1.0, contact_speed_max_m_s=1.0)
    sc.SafetyConfig(fallback=_R(sc.FallbackConfig(), hold_tilt_max_deg=35.0))


def test_that_the_brakes_are_refused_beyond_what_the_hold_and_the_thrust_reach():
    # the hold's reach g·tan(hold_tilt_max) and the level climb g·(T_max/T_hover − 1)
    reach = 9.81 * math.tan(math.radians(sc.FallbackConfig().hold_tilt_max_deg))
    up = 9.81 * (sc.LimitsConfig().thrust_max_norm / sc.LimitsConfig().hover_thrust_norm - 1)
    sc.SafetyConfig(fence=_R(sc.FenceConfig(), brake_accel_m_s2=reach),
                    floor=_R(sc.FloorConfig(), brake_accel_m_s2=up))  # the bounds themselves
    with pytest.raises(ValueError, match=r"^safety: fence\.brake_accel_m_s2 .* exceeds what "):
        sc.SafetyConfig(fence=_R(sc.FenceConfig(), brake_accel_m_s2=reach * 1.01))
    with pytest.raises(ValueError, match=r"^safety: floor\.brake_accel_m_s2 .* exceeds what "):
        sc.SafetyConfig(floor=_R(sc.FloorConfig(), brake_accel_m_s2=up * 1.01))


# The bounds' ends, through the TOML path (build): a closed end is taken, an open end and a
# step past either end are refused. These metadata are made at import time, where mutmut
# credits no test to them (docs/testing.md, safety/config): this pins what they say.
@pytest.mark.parametrize("section, key, value, taken", [
    ("fence", "margin_m", 0.0, True),            # _b(0.0, 100.0): both ends closed
    ("fence", "margin_m", -1e-9, False),
    ("limits", "thrust_max_norm", 1.0, True),    # _b(0.0, 1.0)
    ("limits", "thrust_min_norm", 0.0, True),
    ("limits", "hover_thrust_norm", 0.0, False),  # _b(0.0, 1.0, lo_open=True)
    ("limits", "thrust_rate_max_per_s", 1e3, True),  # _pos(1e3): (0, 1000]
    ("limits", "thrust_rate_max_per_s", 1e3 + 1e-6, False),
    ("watchdog", "telemetry_lost_s", 60.0, True),  # _pos(60.0)
    ("watchdog", "telemetry_lost_s", 60.1, False),
    ("limits", "quat_norm_tol", 0.5, True),       # _pos(0.5)
    ("limits", "quat_norm_tol", 0.51, False),
])
def test_that_each_bound_is_taken_or_refused_at_its_end(section, key, value, taken):
    meta = {f.name: f.metadata for f in dataclasses.fields(
        typing.get_type_hints(sc.SafetyConfig)[section])}[key]
    assert set(meta) == set(bounds()), meta  # the tomlconf keys, so build() reads them
    try:
        build(sc.SafetyConfig, {section: {key: value}}, source="safety.toml")
    except ConfigError as exc:
        # a contradiction with another default is not what this checks: only the range
        assert not taken and exc.key == f"{section}.{key}" and "out of range" in exc.problem, \
            str(exc)
    else:
        assert taken, f"{section}.{key} = {value} was taken"
