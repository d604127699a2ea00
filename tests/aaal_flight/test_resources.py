"""Shipped files by name or by path, and the clear refusal of neither."""

from __future__ import annotations

from pathlib import Path

import pytest

from aaal_flight.cli import main
from aaal_flight.resources import resolve, shipped_names
from mocap.base.tomlconf import ConfigError

REPO = Path(__file__).resolve().parents[2]


def test_that_every_shipped_scenario_and_config_resolves_by_name() -> None:
    for kind, folder in (("scenario", "scenarios"), ("config", "configs")):
        names = shipped_names(kind)
        assert names == sorted(p.stem for p in (REPO / folder).glob("*.toml"))
        for name in names:
            assert resolve(kind, name).read_bytes() == (REPO / folder / f"{name}.toml"
                                                        ).read_bytes()


def test_that_a_path_wins_over_a_shipped_name(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path("quick").write_text("# a local file named like a shipped scenario\n")
    assert resolve("scenario", "quick") == Path("quick")


def test_that_an_unknown_name_is_refused_with_the_shipped_ones() -> None:
    with pytest.raises(ConfigError, match=r"nosuch: .*not a shipped scenario.*quick"):
        resolve("scenario", "nosuch")
    with pytest.raises(ConfigError, match="not a shipped config"):
        resolve("config", "sub/dir/nosuch.toml")


def test_that_aaal_prints_its_version(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("aaal ")
