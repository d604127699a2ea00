"""The flight log: every tick and every decision, written as it happens.

A flight directory holds

* ``ticks.csv`` — one row per control tick: the inputs with their times, the carrier estimate,
  the controller's internals (q, e_p, e_v, u_v, u_a, â_d), its command, what the supervisor let
  through and why. CSV opens in PlotJuggler and pandas as it is; ``aaal report`` plots it.
* ``events.jsonl`` — one JSON object per line: mode changes, supervisor activations and clears
  with their reasons, vehicle commands and their results, errors, the summary.
* ``meta.json`` — the configuration and versions, written first.

What survives what: each row is handed to the OS as soon as it is written (line-buffered
files), so a Ctrl-C, a crash or a SIGKILL of the app loses nothing already written — the OS
still holds it. An ``fsync`` every ``fsync_period_s``, in a thread of its own (on an SD card an
fsync can block for hundreds of milliseconds: never in the control loop), bounds what a power
cut or a kernel crash can take to that period. A disk that fails mid-run (full, unplugged)
raises on write: the log marks itself failed, counts the lost rows and never raises into the
control loop — the flight goes on, the app tells the operator over the ground link and puts
:attr:`FlightLog.failed` in the flight's result. A field that JSON cannot hold is written as
its ``str()``; it never stops the log.
"""

from __future__ import annotations

import csv
import json
import math
import os
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

TICKS = "ticks.csv"
EVENTS = "events.jsonl"
META = "meta.json"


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


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    if isinstance(v, float | np.floating):
        f = float(v)
        return f if math.isfinite(f) else str(f)
    if isinstance(v, np.integer | np.bool_):
        return v.item()
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    return v


def flatten(prefix: str, v: Any, out: dict[str, Any]) -> None:
    """Vectors become ``prefix_x/_y/_z`` (3) or ``prefix_w/_x/_y/_z`` (4) columns."""
    if isinstance(v, np.ndarray | list | tuple) and len(v) in (3, 4):
        names = "xyz" if len(v) == 3 else "wxyz"
        for n, x in zip(names, v, strict=True):
            out[f"{prefix}_{n}"] = float(x)
    else:
        out[prefix] = v


class FlightLog:
    """Incremental writer of one flight directory. Never raises from :meth:`tick`/:meth:`event`."""

    def __init__(self, directory: str | Path, meta: Mapping[str, Any] | None = None,
                 fsync_period_s: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        self.fsync_period_s = fsync_period_s
        self.failed: str | None = None  # why writing stopped, if it did
        self.rows = 0
        self.lost_rows = 0
        self._stop_sync = threading.Event()
        (self.dir / META).write_text(json.dumps(_jsonable(dict(meta or {})), indent=1))
        self._ticks = open(self.dir / TICKS, "w", buffering=1, newline="")  # noqa: SIM115
        self._events = open(self.dir / EVENTS, "w", buffering=1)  # noqa: SIM115
        self._writer: csv.DictWriter | None = None
        self._fields: list[str] = []
        self._sync_thread = threading.Thread(target=self._sync_loop, name="flight-log-fsync",
                                             daemon=True)
        self._sync_thread.start()

    @property
    def ticks_path(self) -> Path:
        return self.dir / TICKS

    @property
    def events_path(self) -> Path:
        return self.dir / EVENTS

    def tick(self, row: Mapping[str, Any]) -> None:
        """One control tick; the first row fixes the columns (later extra keys are dropped)."""
        if self.failed:
            self.lost_rows += 1
            return
        try:
            if self._writer is None:
                self._fields = list(row)
                self._writer = csv.DictWriter(self._ticks, fieldnames=self._fields,
                                              extrasaction="ignore")
                self._writer.writeheader()
            self._writer.writerow(row)
            self.rows += 1
        except (OSError, ValueError) as exc:
            self._fail(exc)

    def event(self, kind: str, t_s: float, **fields: Any) -> None:
        """One event line ``{"t_s", "kind", ...}``."""
        if self.failed:
            return
        line = json.dumps(_jsonable({"t_s": t_s, "kind": kind, **fields}), default=str)
        try:
            self._events.write(line + "\n")
        except (OSError, ValueError) as exc:
            self._fail(exc)

    def _sync_loop(self) -> None:
        while not self._stop_sync.wait(self.fsync_period_s):
            try:
                for f in (self._ticks, self._events):
                    f.flush()
                    os.fsync(f.fileno())
            except (OSError, ValueError):
                pass  # a failing disk shows in the writes themselves

    def _fail(self, exc: BaseException) -> None:
        self.failed = f"{type(exc).__name__}: {exc}"
        self.lost_rows += 1

    def close(self) -> None:
        self._stop_sync.set()
        self._sync_thread.join(timeout=2.0)
        for f in (self._ticks, self._events):
            try:
                f.flush()
                os.fsync(f.fileno())
            except (OSError, ValueError):
                pass
            try:
                f.close()
            except OSError:
                pass

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_ticks(directory: str | Path) -> dict[str, np.ndarray]:
    """The numeric columns of ``ticks.csv`` as arrays (text columns as object arrays); a row
    cut short by a crash at the very end is skipped."""
    path = Path(directory) / TICKS
    if not path.exists():
        raise FileNotFoundError(f"{path}: no ticks.csv (is this a flight directory?)")
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise ValueError(f"{path}: empty log") from None
        rows = [r for r in reader if len(r) == len(header)]
    cols: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        raw = [r[i] for r in rows]
        try:
            cols[name] = np.array([float(x) if x != "" else np.nan for x in raw])
        except ValueError:
            cols[name] = np.array(raw, dtype=object)
    return cols


def read_events(directory: str | Path) -> list[dict[str, Any]]:
    """Events of a flight; a last line cut by a crash is skipped."""
    out = []
    path = Path(directory) / EVENTS
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out
