"""Config loading: each kind of bad input names the file, the key and what was expected."""

from dataclasses import dataclass, field
from typing import Literal

import pytest

from mocap.base.tomlconf import ConfigError, apply_overrides, bounds, build, load, positive


@dataclass(frozen=True)
class Inner:
    gain_per_s: float = field(default=1.0, metadata=positive())
    kind: Literal["po", "shc"] = "po"


@dataclass(frozen=True)
class Outer:
    rate_hz: int = field(default=100, metadata=bounds(1, 1000))
    enabled: bool = True
    inner: Inner = field(default_factory=Inner)
    k: tuple[float, float, float] = (1.0, 2.0, 3.0)


def test_that_defaults_build_and_values_override():
    cfg = build(Outer, {"rate_hz": 250, "inner": {"kind": "shc"}})
    assert cfg.rate_hz == 250 and cfg.inner.kind == "shc" and cfg.inner.gain_per_s == 1.0


@pytest.mark.parametrize("table, key, expected", [
    ({"rate": 1}, "rate", "unknown key, expected one of"),
    ({"rate_hz": "fast"}, "rate_hz", "expected an integer"),
    ({"rate_hz": 5000}, "rate_hz", "out of range, expected a value in [1, 1000]"),
    ({"inner": {"gain_per_s": -1.0}}, "inner.gain_per_s", "out of range"),
    ({"inner": {"kind": "xyz"}}, "inner.kind", "expected one of 'po', 'shc'"),
    ({"inner": 3}, "inner", "expected a table"),
    ({"enabled": 1}, "enabled", "expected true or false"),
    ({"k": [1.0, 2.0]}, "k", "expected a list of 3 values"),
    ({"inner": {"bogus": 1}}, "inner.bogus", "unknown key"),
])
def test_that_bad_values_name_file_key_and_expectation(table, key, expected):
    with pytest.raises(ConfigError) as err:
        build(Outer, table, source="arena.toml")
    assert err.value.source == "arena.toml"
    assert err.value.key == key
    assert expected in str(err.value)


def test_that_a_missing_or_broken_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load(Outer, tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("rate_hz = = 3\n")
    with pytest.raises(ConfigError, match="bad.toml: <top level>: not valid TOML"):
        load(Outer, bad)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"rate_hz = 3\n\xff\xfe\n")
    with pytest.raises(ConfigError, match="binary.toml: <top level>: not valid TOML: not UTF-8"):
        load(Outer, binary)
    with pytest.raises(ConfigError, match="cannot read the file"):
        load(Outer, tmp_path)  # a directory


def test_that_overrides_parse_toml_values_and_bare_words():
    table = apply_overrides({"inner": {}}, ["rate_hz=200", "inner.kind=shc", "k=[1, 2, 4]"])
    cfg = build(Outer, table)
    assert cfg.rate_hz == 200 and cfg.inner.kind == "shc" and cfg.k == (1.0, 2.0, 4.0)
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        apply_overrides({}, ["rate_hz"])
