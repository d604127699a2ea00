"""``aaal log export LOG --csv``: the flight log as CSV, for spreadsheets and PlotJuggler's CSV
loader (which wants one time column per file: ``t_s``).

* ``ticks.csv`` — one row per control tick, the columns of ``/aaal/tick`` (the first row's);
* ``events.csv`` — ``t_s, kind, text`` and the rest of each event as JSON;
* one CSV per other ``aaal.*`` topic (``mocap_<body>.csv``, ``px4_clock.csv``, …), nested
  fields flattened as ``field_x/_y/_z`` (``_w`` first for quaternions).

Foxglove's own records (poses, transforms, images, log lines) repeat the tick row or are
images: they are not exported.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from aaal_flight.log.reader import iter_messages

_SKIP_SCHEMA_PREFIX = "foxglove."


def _flat(prefix: str, v: Any, out: dict[str, Any]) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _flat(f"{prefix}_{k}" if prefix else str(k), x, out)
    elif isinstance(v, list) and len(v) in (3, 4) and all(isinstance(x, int | float)
                                                          or x is None for x in v):
        for n, x in zip("xyz" if len(v) == 3 else "wxyz", v, strict=True):
            out[f"{prefix}_{n}"] = x
    elif isinstance(v, list):
        out[prefix] = json.dumps(v)
    else:
        out[prefix] = v


def _file_name(topic: str) -> str:
    return topic.strip("/").replace("/", "_") + ".csv"


def export_csv(log: str | Path, out_dir: str | Path | None = None) -> dict[str, int]:
    """Write the CSV files of a flight log into ``out_dir`` (default: ``LOG/csv``); returns
    ``{path: rows}``."""
    out = Path(out_dir) if out_dir is not None else Path(log) / "csv"
    out.mkdir(parents=True, exist_ok=True)
    rows: dict[str, list[dict[str, Any]]] = {}
    for m in iter_messages(log):
        if m.schema.startswith(_SKIP_SCHEMA_PREFIX):
            continue
        d = m.json()
        if m.topic == "/aaal/tick":
            name, row = "ticks.csv", d
        elif m.topic == "/aaal/events":
            rest = {k: v for k, v in d.items() if k not in ("t_s", "kind", "text")}
            name = "events.csv"
            row = {"t_s": d.get("t_s"), "kind": d.get("kind"), "text": d.get("text", ""),
                   "fields": json.dumps(rest, default=str)}
        else:
            name, row = _file_name(m.topic), {}
            row["t_s"] = m.log_time_ns * 1e-9
            _flat("", d, row)
        rows.setdefault(name, []).append(row)
    written: dict[str, int] = {}
    for name, rs in rows.items():
        fields: list[str] = []
        for r in rs if name != "ticks.csv" else rs[:1]:
            fields += [k for k in r if k not in fields]
        path = out / name
        with path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
            w.writeheader()
            for r in rs:
                w.writerow({k: ("" if v is None else v) for k, v in r.items()})
        written[str(path)] = len(rs)
    return written
