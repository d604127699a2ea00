"""The files the project ships (scenarios, flight configurations, broker templates), found by
name or by path, in a repository checkout and in an installed wheel alike.

In the repository ``aaal_flight/_data/{scenarios,configs,mosquitto}`` are links to the
top-level ``scenarios/``, ``configs/`` and ``config/mosquitto/`` (where people edit them); the
wheel carries copies as package data. Nothing here looks for the repository itself, so an
install outside it works (issue 23).
"""

from __future__ import annotations

import argparse
from importlib.resources import files
from pathlib import Path

from mocap.base.tomlconf import ConfigError


class MissingExtra(RuntimeError):
    """A feature needs an optional extra that is not installed (``pip install 'aaal[NAME]'``)."""

    def __init__(self, extra: str, module: str) -> None:
        self.extra = extra
        super().__init__(f"this needs {module}, which is not installed: "
                         f"pip install 'aaal[{extra}]'")


# kind → folder under aaal_flight/_data
KINDS: dict[str, str] = {"scenario": "scenarios", "config": "configs", "mosquitto": "mosquitto"}


def shipped_dir(kind: str) -> Path:
    """The folder of the shipped files of ``kind`` ("scenario", "config", "mosquitto")."""
    return Path(str(files("aaal_flight") / "_data" / KINDS[kind]))


def shipped_names(kind: str) -> list[str]:
    """The names (file stems) of the shipped TOML files of ``kind``."""
    return sorted(p.stem for p in shipped_dir(kind).glob("*.toml"))


def shipped(kind: str, name: str) -> Path:
    """The shipped file ``name`` of ``kind`` (``name`` with or without ``.toml``)."""
    stem = name[:-5] if name.endswith(".toml") else name
    return shipped_dir(kind) / f"{stem}.toml"


def resolve(kind: str, name_or_path: str | Path) -> Path:
    """A file by path (as given) or, for a bare name such as ``quick`` or ``dry_run``, the
    shipped one. Refused with what exists when it is neither."""
    p = Path(name_or_path)
    if p.exists():
        return p
    if p.parent == Path(".") and (cand := shipped(kind, p.name)).is_file():
        return cand
    names = ", ".join(shipped_names(kind))
    raise ConfigError(str(name_or_path), "", f"no such file, and not a shipped {kind} "
                      f"(shipped: {names})")


def arg_type(kind: str):
    """An argparse ``type=`` that resolves a name or path of ``kind`` to a path string."""
    def convert(text: str) -> str:
        try:
            return str(resolve(kind, text))
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    convert.__name__ = f"{kind} name or path"
    return convert
