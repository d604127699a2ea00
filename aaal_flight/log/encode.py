"""Helpers of the flight log's writer: the flight directory, JSON-safe values, the tick row's
flat columns, and a file whose position is counted rather than asked of the OS."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np


def new_flight_dir(root: str | Path, label: str = "flight") -> Path:
    """A fresh ``root/<UTC time>-<label>`` directory (a counter is appended if it exists)."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    root = Path(root)
    for n in range(1000):
        d = root / (f"{stamp}-{label}" + (f"-{n}" if n else ""))
        try:
            d.mkdir(parents=True, exist_ok=False)
            return d
        except FileExistsError:
            continue
    raise RuntimeError(f"cannot create a flight directory under {root}")


def jsonable(v: Any, nonfinite: Callable[[float], Any] = str) -> Any:
    """JSON-safe: arrays as lists, NaN/inf through ``nonfinite`` (text in events, null in the
    tick row so plotting tools parse it)."""
    if isinstance(v, np.ndarray):
        return [jsonable(x, nonfinite) for x in v.tolist()]
    if isinstance(v, float | np.floating):
        f = float(v)
        return f if math.isfinite(f) else nonfinite(f)
    if isinstance(v, np.integer | np.bool_):
        return v.item()
    if isinstance(v, Mapping):
        return {str(k): jsonable(x, nonfinite) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [jsonable(x, nonfinite) for x in v]
    return v


def null(_: float) -> None:
    return None


def flatten(prefix: str, v: Any, out: dict[str, Any]) -> None:
    """Vectors become ``prefix_x/_y/_z`` (3) or ``prefix_w/_x/_y/_z`` (4) columns."""
    if isinstance(v, np.ndarray | list | tuple) and len(v) in (3, 4):
        names = "xyz" if len(v) == 3 else "wxyz"
        for n, x in zip(names, v, strict=True):
            out[f"{prefix}_{n}"] = float(x)
    else:
        out[prefix] = v


class Counted:
    """The log file with its position counted, not asked of the OS: mcap's writer asks
    ``tell()`` per chunk, which a pipe (or a stream to another machine) cannot answer."""

    def __init__(self, fh: Any) -> None:
        self._fh = fh
        self._n = 0

    def write(self, data: bytes) -> int:
        self._fh.write(data)
        self._n += len(data)
        return len(data)

    def tell(self) -> int:
        return self._n

    def flush(self) -> None:
        self._fh.flush()

    def fileno(self) -> int:
        return self._fh.fileno()

    def close(self) -> None:
        self._fh.close()


def finite(v: list) -> bool:
    return all(isinstance(x, int | float) and math.isfinite(x) for x in v)
