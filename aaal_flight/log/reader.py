"""Reading a flight log back — whole, or cut short by a crash or a power loss.

A file the app could not close has no summary or footer, and may end inside a record (a chunk
half written when the power went). :func:`iter_messages` reads it with mcap's stream reader,
record after record in file order, and stops quietly at the first record that is not whole:
everything in the chunks before the cut reads back. :func:`recover` rewrites those messages as
a valid, indexed MCAP (what Foxglove needs to open it), keeping the cut original beside it.

A flight directory from before the MCAP log (``ticks.csv`` + ``events.jsonl``) still reads.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

FLIGHT = "flight.mcap"
LEGACY_TICKS, LEGACY_EVENTS = "ticks.csv", "events.jsonl"


@dataclass(frozen=True)
class LogMessage:
    topic: str
    schema: str
    log_time_ns: int
    data: bytes

    def json(self) -> Any:
        return json.loads(self.data)


def flight_file(log: str | Path) -> Path:
    """The MCAP file of a flight directory (or the file itself)."""
    p = Path(log)
    return p / FLIGHT if p.is_dir() else p


def _records(path: Path, stats: dict[str, Any] | None = None) -> Iterator[Any]:
    """The records of ``path`` in file order, up to the first that is not whole."""
    with path.open("rb") as fh:
        try:
            yield from StreamReader(fh, validate_crcs=True, record_size_limit=1 << 28).records
        except Exception as exc:  # noqa: BLE001 - EndOfFile, a bad CRC, zstd, struct: the cut
            if stats is not None:
                stats["cut"] = f"{type(exc).__name__}: {exc}"
            return
    if stats is not None:
        stats.setdefault("cut", None)


def iter_messages(log: str | Path, topics: Iterable[str] | None = None,
                  stats: dict[str, Any] | None = None) -> Iterator[LogMessage]:
    """The messages of a flight log in the order they were written (``topics``: only those).
    ``stats["cut"]`` says why reading stopped early (``None``: the file is whole)."""
    path = flight_file(log)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no {FLIGHT} (is this a flight directory?)")
    want = set(topics) if topics is not None else None
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    for rec in _records(path, stats):
        if isinstance(rec, Schema):
            schemas[rec.id] = rec.name
        elif isinstance(rec, Channel):
            channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
        elif isinstance(rec, Message):
            topic, schema = channels.get(rec.channel_id, ("", ""))
            if want is None or topic in want:
                yield LogMessage(topic, schema, rec.log_time, rec.data)


def read_meta(log: str | Path) -> dict[str, Any]:
    """The flight's configuration: ``meta.json``, else the MCAP's ``aaal`` metadata."""
    d = Path(log) if Path(log).is_dir() else Path(log).parent
    try:
        return json.loads((d / "meta.json").read_text())
    except (OSError, ValueError):
        pass
    path = flight_file(log)
    if path.exists():
        for rec in _records(path):
            if isinstance(rec, Metadata) and rec.name == "aaal":
                return json.loads(rec.metadata.get("meta_json", "{}"))
            if isinstance(rec, Message):
                break
    return {}


def columns(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Rows with the keys of the first as columns: numbers as float arrays (``None`` → NaN),
    anything else as object arrays."""
    if not rows:
        return {}
    cols: dict[str, np.ndarray] = {}
    for name in rows[0]:
        raw = [r.get(name) for r in rows]
        if all(v is None or (isinstance(v, int | float) and not isinstance(v, bool))
               or isinstance(v, bool) for v in raw):
            cols[name] = np.array([np.nan if v is None else float(v) for v in raw])
        else:
            cols[name] = np.array(["" if v is None else v for v in raw], dtype=object)
    return cols


def read_ticks(log: str | Path) -> dict[str, np.ndarray]:
    """The tick rows as columns (:func:`columns`); a cut file gives the rows before the cut."""
    d = Path(log)
    if d.is_dir() and not (d / FLIGHT).exists() and (d / LEGACY_TICKS).exists():
        return _read_legacy_ticks(d / LEGACY_TICKS)
    rows = [m.json() for m in iter_messages(log, ["/aaal/tick"])]
    if not rows:
        raise ValueError(f"{flight_file(log)}: no tick rows in this log")
    return columns(rows)


def read_events(log: str | Path) -> list[dict[str, Any]]:
    """The events of a flight, in order."""
    d = Path(log)
    if d.is_dir() and not (d / FLIGHT).exists():
        path = d / LEGACY_EVENTS
        out = []
        for line in (path.read_text().splitlines() if path.exists() else []):
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
        return out
    return [m.json() for m in iter_messages(log, ["/aaal/events"])]


def _read_legacy_ticks(path: Path) -> dict[str, np.ndarray]:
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


def recover(log: str | Path) -> dict[str, Any]:
    """Rewrite a cut flight log as a valid MCAP holding every message before the cut.

    The cut original is kept as ``flight.mcap.cut``. Returns ``{"messages", "cut", "path"}``;
    a whole file is left as it is (``cut`` is ``None``)."""
    path = flight_file(log)
    stats: dict[str, Any] = {}
    recs = list(_records(path, stats))
    if stats.get("cut") is None:
        n = sum(isinstance(r, Message) for r in recs)
        return {"messages": n, "cut": None, "path": str(path)}
    tmp = path.with_suffix(".mcap.tmp")
    n = 0
    with tmp.open("wb") as fh:
        w = Writer(fh, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start(profile="", library="aaal recover")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        channel_schema: dict[int, int] = {}
        for r in recs:
            if isinstance(r, Schema):
                schema_ids[r.id] = w.register_schema(r.name, r.encoding, r.data)
            elif isinstance(r, Channel):
                channel_schema[r.id] = r.schema_id
                channel_ids[r.id] = w.register_channel(
                    r.topic, r.message_encoding, schema_ids.get(r.schema_id, 0), r.metadata)
            elif isinstance(r, Metadata):
                w.add_metadata(r.name, dict(r.metadata))
            elif isinstance(r, Message) and r.channel_id in channel_ids:
                w.add_message(channel_ids[r.channel_id], r.log_time, r.data, r.publish_time,
                              r.sequence)
                n += 1
        w.finish()
    path.replace(path.with_name(path.name + ".cut"))
    tmp.replace(path)
    return {"messages": n, "cut": stats["cut"], "path": str(path)}
