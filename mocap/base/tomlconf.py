"""TOML → frozen dataclass loading with checks that name the file, the key and what was expected.

Every parameter of the project is declared once, as a field of a frozen dataclass with its
unit in its name and its bounds in the field metadata::

    @dataclass(frozen=True)
    class LogicConfig:
        r_m_m: float = field(default=0.3, metadata=bounds(0.01, 5.0))

This module turns a parsed TOML table into such a dataclass tree: unknown keys, wrong types
and out-of-range values raise :class:`ConfigError`. It lives in ``mocap/`` because that is the
one package both the app and the stub world may import (see docs/design-notes.md); it depends on
nothing of ours.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value was refused. ``str()`` reads ``file: key: problem``."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        super().__init__(f"{source}: {key or '<top level>'}: {problem}")


def bounds(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           hi_open: bool = False) -> dict[str, Any]:
    """Field metadata declaring the allowed closed (or open) interval of a number."""
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open}


def positive() -> dict[str, Any]:
    """Field metadata for a strictly positive number."""
    return bounds(0.0, None, lo_open=True)


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return "one of " + ", ".join(repr(m.value) for m in tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0])}"
        return f"a list of {len(args)} values ({', '.join(_describe(a) for a in args)})"
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if dataclasses.is_dataclass(tp):
        return "a table"
    return str(tp)


def _check_bounds(value: float, meta: Mapping[str, Any], source: str, key: str) -> None:
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is None and hi is None:
        return
    ok = True
    if lo is not None:
        ok &= value > lo if meta.get("lo_open") else value >= lo
    if hi is not None:
        ok &= value < hi if meta.get("hi_open") else value <= hi
    if not ok:
        lb = "(" if meta.get("lo_open") else "["
        rb = ")" if meta.get("hi_open") else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise ConfigError(source, key, f"{value!r} is out of range, expected a value in "
                                       f"{lb}{lo_s}, {hi_s}{rb}")


def _convert(tp: Any, raw: Any, meta: Mapping[str, Any], source: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if raw is None:
            return None
        if len(args) == 1:
            return _convert(args[0], raw, meta, source, key)
        raise ConfigError(source, key, f"unsupported union type {tp}")
    if dataclasses.is_dataclass(tp):
        if not isinstance(raw, Mapping):
            raise ConfigError(source, key, f"expected a table, got {raw!r}")
        return build(tp, raw, source=source, prefix=key)
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if raw not in allowed:
            raise ConfigError(source, key, f"{raw!r} is not allowed, expected {_describe(tp)}")
        return raw
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(raw)
        except ValueError:
            raise ConfigError(source, key, f"{raw!r} is not allowed, expected {_describe(tp)}") \
                from None
    if origin is tuple:
        if not isinstance(raw, list | tuple):
            raise ConfigError(source, key, f"expected {_describe(tp)}, got {raw!r}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, meta, source, f"{key}[{i}]")
                         for i, v in enumerate(raw))
        if len(raw) != len(args):
            raise ConfigError(source, key, f"expected {_describe(tp)}, got {len(raw)} values")
        return tuple(_convert(a, v, meta, source, f"{key}[{i}]")
                     for i, (a, v) in enumerate(zip(args, raw, strict=True)))
    if tp is bool:
        if not isinstance(raw, bool):
            raise ConfigError(source, key, f"expected true or false, got {raw!r}")
        return raw
    if tp is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ConfigError(source, key, f"expected an integer, got {raw!r}")
        _check_bounds(raw, meta, source, key)
        return raw
    if tp is float:
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise ConfigError(source, key, f"expected a number, got {raw!r}")
        value = float(raw)
        if not math.isfinite(value):
            raise ConfigError(source, key, f"expected a finite number, got {raw!r}")
        _check_bounds(value, meta, source, key)
        return value
    if tp is str:
        if not isinstance(raw, str):
            raise ConfigError(source, key, f"expected a string, got {raw!r}")
        return raw
    raise ConfigError(source, key, f"unsupported field type {tp}")


def build(cls: type[T], table: Mapping[str, Any], *, source: str = "<config>",
          prefix: str = "") -> T:
    """Build dataclass ``cls`` from a parsed TOML table; missing keys take their defaults."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = sorted(set(table) - set(fields))
    if unknown:
        key = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ConfigError(source, key, "unknown key, expected one of: "
                                       + ", ".join(sorted(fields)))
    kwargs: dict[str, Any] = {}
    for name, raw in table.items():
        key = f"{prefix}.{name}" if prefix else name
        kwargs[name] = _convert(hints[name], raw, fields[name].metadata, source, key)
    try:
        obj = cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:  # __post_init__ cross-checks
        raise ConfigError(source, prefix, str(exc)) from None
    # Defaults are checked too, so a bad default in code cannot hide behind a file.
    for name, f in fields.items():
        if name not in kwargs:
            value = getattr(obj, name)
            if isinstance(value, int | float) and not isinstance(value, bool):
                _check_bounds(value, f.metadata, f"{cls.__name__} default",
                              f"{prefix}.{name}" if prefix else name)
    return obj


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse one ``--set a.b.c=value`` override; the value is read as a TOML value.

    A bare word that is not valid TOML (``--set estimator.kind=kf``) is taken as a string.
    """
    if "=" not in text:
        raise ConfigError("--set", text, "expected KEY=VALUE, e.g. carrier.omega_rad_s=1.2")
    key, _, value_text = text.partition("=")
    path = [p for p in key.strip().split(".") if p]
    if not path:
        raise ConfigError("--set", text, "empty key")
    try:
        value = tomllib.loads(f"v = {value_text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = value_text.strip()
    return path, value


def apply_overrides(table: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Return a copy of ``table`` with every ``KEY=VALUE`` override merged in."""
    out = _deep_copy(table)
    for text in overrides:
        path, value = parse_override(text)
        node = out
        for part in path[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError("--set", ".".join(path), f"{part!r} is not a table")
            node = nxt
        node[path[-1]] = value
    return out


def _deep_copy(table: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in table.items()}


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O and syntax errors into :class:`ConfigError`."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(str(p), "", "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(p), "", f"not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(str(p), "", f"not valid TOML: not UTF-8 text ({exc.reason} at byte "
                                      f"{exc.start})") from None
    except OSError as exc:  # a directory, no permission, an I/O error
        raise ConfigError(str(p), "", f"cannot read the file: {exc.strerror or exc}") from None


def load(cls: type[T], path: str | Path | None, overrides: list[str] | None = None) -> T:
    """Load ``cls`` from a TOML file with optional ``KEY=VALUE`` overrides; without a file,
    from the defaults and the overrides alone (errors then name ``--set``)."""
    table = apply_overrides(read_toml(path) if path else {}, overrides or [])
    return build(cls, table, source=str(path) if path else "--set")
