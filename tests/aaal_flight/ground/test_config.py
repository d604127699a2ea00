"""GroundLinkConfig: refuses what it cannot fly with, and keeps passwords out of the TOML."""

from __future__ import annotations

from pathlib import Path

import pytest

from aaal_flight.ground import GroundLinkConfig
from mocap.base.tomlconf import ConfigError, build


@pytest.mark.parametrize("table, key", [
    ({"prot": 1883}, "prot"),
    ({"port": 0}, "port"),
    ({"telemetry_rate_hz": 0.0}, "telemetry_rate_hz"),
    ({"tls": {"enabled": True, "cafile": "x"}}, "tls.cafile"),
    ({"password": "hunter2"}, "password"),
])
def test_that_bad_keys_and_values_are_refused_with_the_key(table: dict, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        build(GroundLinkConfig, table, source="flight.toml")
    assert err.value.key == key and "flight.toml" in str(err.value)


@pytest.mark.parametrize("table", [{"vehicle_id": "a/b"}, {"topic_prefix": "#"},
                                   {"reconnect_min_s": 2.0, "reconnect_max_s": 1.0}])
def test_that_cross_checks_refuse_unusable_topics_and_backoff(table: dict) -> None:
    with pytest.raises(ConfigError):
        build(GroundLinkConfig, table, source="flight.toml")


def test_that_the_password_comes_from_its_file_or_the_environment(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pw = tmp_path / "pw"
    pw.write_text("s3cret\n")
    assert GroundLinkConfig(password_file=str(pw)).password() == "s3cret"
    monkeypatch.setenv("AAAL_MQTT_PASSWORD", "from-env")
    assert GroundLinkConfig().password() == "from-env"
    with pytest.raises(ConfigError):
        GroundLinkConfig(password_file=str(tmp_path / "missing")).password()
    assert GroundLinkConfig().topic("cmd") == "aaal/follower1/cmd"
