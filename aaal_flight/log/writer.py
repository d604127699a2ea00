"""The flight log: every tick and every decision, written as it happens.

A flight directory holds

* ``ticks.csv`` — one row per control tick: the inputs with their times, the carrier estimate,
  the controller's internals (q, e_p, e_v, u_v, u_a, â_d), its command, what the supervisor let
  through and why. CSV opens in PlotJuggler and pandas as it is; ``aaal report`` plots it.
* ``events.jsonl`` — one JSON object per line: mode changes, supervisor activations and clears
  with their reasons, vehicle commands and their results, errors, the summary.
* ``meta.json`` — the configuration and versions, written first.

What survives what: the control loop only queues; the writer thread hands each row to the OS
as soon as it takes it (line-buffered files), so a Ctrl-C, a crash or a SIGKILL of the app loses
at most the rows still queued (:meth:`FlightLog.wait_written` waits for them) — the OS holds
the rest. No write, open or fsync runs on the loop's thread: on an SD card one can block for
hundreds of milliseconds. An ``fsync`` every ``fsync_period_s`` bounds what a power cut or a
kernel crash can take to that period; ``meta.json`` and the directory itself are fsynced when
the log starts. A disk that fails mid-run (full, unplugged, EIO on write or on fsync) marks the
log failed, counts the lost rows and never raises into the control loop — the flight goes on,
the app tells the operator over the ground link and puts :attr:`FlightLog.failed` in the
flight's result. A field that JSON cannot hold is written as its ``str()``; it never stops the
log.
"""

from __future__ import annotations

import csv
import json
import math
import os
import threading
import time
from collections import deque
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
    """Incremental writer of one flight directory. Never raises from :meth:`tick`/:meth:`event`.

    :meth:`tick` and :meth:`event` only queue (a row is copied, an event line encoded, so later
    changes to the caller's data do not leak in); one writer thread opens the files, writes
    ``meta.json`` (fsynced, and the directory with it, so the files exist after a power cut),
    writes the rows as they come and fsyncs every ``fsync_period_s``. A write or fsync that
    fails (disk full, EIO) marks the log failed: :attr:`failed` says why, later rows are
    counted in :attr:`lost_rows`. ``fsync`` is ``os.fsync`` (a test may pass one that fails, as
    a dying SD card does).
    """

    def __init__(self, directory: str | Path, meta: Mapping[str, Any] | None = None,
                 fsync_period_s: float = 1.0, clock: Callable[[], float] = time.monotonic,
                 *, fsync: Callable[[int], None] = os.fsync, queue_len: int = 65536) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        self._fsync = fsync
        self.fsync_period_s = fsync_period_s
        self.failed: str | None = None  # why writing stopped, if it did
        self.rows = 0
        self.lost_rows = 0
        self.fsyncs = 0
        self._meta = json.dumps(_jsonable(dict(meta or {})), indent=1)
        self._queue: deque[tuple[str, Any]] = deque()
        self._queue_len = queue_len
        self._busy = False  # the writer holds items taken from the queue
        self._stop = False
        self._cv = threading.Condition()
        self._ticks: Any = None
        self._events: Any = None
        self._writer: csv.DictWriter | None = None
        self._fields: list[str] = []
        self._thread = threading.Thread(target=self._run, name="flight-log-writer",
                                        daemon=True)
        self._thread.start()

    @property
    def ticks_path(self) -> Path:
        return self.dir / TICKS

    @property
    def events_path(self) -> Path:
        return self.dir / EVENTS

    def tick(self, row: Mapping[str, Any]) -> None:
        """One control tick; the first row fixes the columns (later extra keys are dropped)."""
        self._put("tick", dict(row))

    def event(self, kind: str, t_s: float, **fields: Any) -> None:
        """One event line ``{"t_s", "kind", ...}``."""
        if self.failed:
            return
        try:
            line = json.dumps(_jsonable({"t_s": t_s, "kind": kind, **fields}), default=str)
        except (TypeError, ValueError) as exc:  # e.g. a circular structure: say so, go on
            line = json.dumps({"t_s": t_s, "kind": kind, "unencodable": str(exc)})
        self._put("event", line)

    def _put(self, kind: str, item: Any) -> None:
        with self._cv:
            if self.failed or len(self._queue) >= self._queue_len:
                if kind == "tick":
                    self.lost_rows += 1
                return
            self._queue.append((kind, item))
            self._cv.notify()

    def wait_written(self, timeout_s: float = 5.0) -> bool:
        """Block until everything queued so far is written (True) or ``timeout_s`` passed."""
        with self._cv:
            return self._cv.wait_for(lambda: not (self._queue or self._busy) or
                                     not self._thread.is_alive(), timeout_s)

    # ----- the writer thread -------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._open()
        except OSError as exc:
            self._fail(exc)
        next_sync = self._clock() + self.fsync_period_s
        while True:
            with self._cv:
                self._busy = False
                self._cv.notify_all()
                self._cv.wait_for(lambda: self._queue or self._stop,
                                  max(0.0, next_sync - self._clock()))
                items = list(self._queue)
                self._queue.clear()
                self._busy = bool(items)
                stop = self._stop
            for kind, item in items:
                self._write(kind, item)
            if stop or self._clock() >= next_sync:
                self._sync()
                next_sync = self._clock() + self.fsync_period_s
            if stop:
                with self._cv:
                    if self._queue:
                        continue
                break
        self._close_files()
        with self._cv:
            self._busy = False
            self._cv.notify_all()

    def _open(self) -> None:
        meta = self.dir / META
        with open(meta, "w") as fh:
            fh.write(self._meta)
            fh.flush()
            self._fsync(fh.fileno())
        self._ticks = open(self.dir / TICKS, "w", buffering=1, newline="")  # noqa: SIM115
        self._events = open(self.dir / EVENTS, "w", buffering=1)  # noqa: SIM115
        # The directory entry of each new file is only durable once the directory is synced.
        fd = os.open(self.dir, os.O_RDONLY)
        try:
            self._fsync(fd)
        finally:
            os.close(fd)

    def _write(self, kind: str, item: Any) -> None:
        if self.failed:
            if kind == "tick":
                self._count_lost()
            return
        try:
            if kind == "event":
                self._events.write(item + "\n")
                return
            if self._writer is None:
                self._fields = list(item)
                self._writer = csv.DictWriter(self._ticks, fieldnames=self._fields,
                                              extrasaction="ignore")
                self._writer.writeheader()
            self._writer.writerow(item)
            self.rows += 1
        except (OSError, ValueError) as exc:
            self._fail(exc, lost=kind == "tick")

    def _sync(self) -> None:
        if self.failed:
            return
        try:
            for f in (self._ticks, self._events):
                f.flush()
                self._fsync(f.fileno())
            self.fsyncs += 1
        except (OSError, ValueError) as exc:
            # Before, a failing fsync was swallowed: the log looked fine while nothing reached
            # the disk. It is the disk failing: say so.
            self._fail(exc, lost=False)

    def _count_lost(self) -> None:
        with self._cv:
            self.lost_rows += 1

    def _fail(self, exc: BaseException, *, lost: bool = True) -> None:
        with self._cv:
            if self.failed is None:
                self.failed = f"{type(exc).__name__}: {exc}"
            if lost:
                self.lost_rows += 1

    def _close_files(self) -> None:
        for f in (self._ticks, self._events):
            if f is None:
                continue
            try:
                f.close()
            except OSError:
                pass

    def close(self) -> None:
        """Write what is queued, fsync, close (bounded: the writer gets 10 s)."""
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._thread.join(timeout=10.0)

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
