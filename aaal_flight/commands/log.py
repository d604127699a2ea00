"""``aaal log {info,export,recover} LOG``: what a flight log holds, CSV export, crash recovery."""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter


def register(subparsers) -> None:
    p = subparsers.add_parser("log", help="flight log tools: info, export --csv, recover",
                              description="Tools for a flight log directory (flight.mcap, "
                              "docs/flight-log.md).")
    sub = p.add_subparsers(dest="log_cmd", required=True)
    info = sub.add_parser("info", help="topics, message counts, time span; whether it is cut",
                          description="List the topics of a flight log with their schemas and "
                          "message counts; say whether the file is whole or cut by a crash.")
    info.add_argument("log", help="flight log directory (or its flight.mcap)")
    info.add_argument("--json", action="store_true", help="print the result as JSON")
    info.set_defaults(func=run_info)
    ex = sub.add_parser("export", help="write the log as CSV (spreadsheets, PlotJuggler)",
                        description="Write ticks.csv, events.csv and one CSV per raw-input "
                        "topic (time column t_s) for spreadsheets and PlotJuggler's CSV loader.")
    ex.add_argument("log", help="flight log directory (or its flight.mcap)")
    ex.add_argument("--csv", action="store_true", required=True, help="CSV (the only format)")
    ex.add_argument("--out", default=None, help="output directory (default: LOG/csv)")
    ex.add_argument("--json", action="store_true", help="print {path: rows} as JSON")
    ex.set_defaults(func=run_export)
    rc = sub.add_parser("recover", help="rewrite a log cut by a crash as a valid MCAP",
                        description="Read a flight.mcap cut mid-chunk (SIGKILL, power loss) "
                        "up to its last whole record and rewrite it as a valid, indexed MCAP; "
                        "the cut original is kept as flight.mcap.cut. A whole file is left as "
                        "it is.")
    rc.add_argument("log", help="flight log directory (or its flight.mcap)")
    rc.add_argument("--json", action="store_true", help="print the result as JSON")
    rc.set_defaults(func=run_recover)


def _fail(exc: Exception) -> int:
    print(f"aaal log: {exc}", file=sys.stderr)
    return 2


def run_info(args: argparse.Namespace) -> int:
    from aaal_flight.log.reader import flight_file, iter_messages
    stats: dict = {}
    counts: Counter = Counter()
    schemas: dict[str, str] = {}
    t0 = t1 = None
    try:
        for m in iter_messages(args.log, stats=stats):
            counts[m.topic] += 1
            schemas[m.topic] = m.schema
            t = m.log_time_ns * 1e-9
            t0 = t if t0 is None else min(t0, t)
            t1 = t if t1 is None else max(t1, t)
    except (FileNotFoundError, OSError) as exc:
        return _fail(exc)
    out = {"path": str(flight_file(args.log)), "cut": stats.get("cut"),
           "t_first_s": t0, "t_last_s": t1,
           "topics": {k: {"schema": schemas[k], "messages": n} for k, n in sorted(counts.items())}}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{out['path']}: " + ("whole" if out["cut"] is None else f"cut ({out['cut']})"))
        if t0 is not None:
            print(f"  {t1 - t0:.1f} s of messages")
        for k, v in out["topics"].items():
            print(f"  {k:<28} {v['schema']:<26} {v['messages']}")
    return 0


def run_export(args: argparse.Namespace) -> int:
    from aaal_flight.log.export import export_csv
    try:
        written = export_csv(args.log, args.out)
    except (FileNotFoundError, OSError) as exc:
        return _fail(exc)
    if args.json:
        print(json.dumps(written))
    else:
        for path, n in written.items():
            print(f"{path}  ({n} rows)")
    return 0


def run_recover(args: argparse.Namespace) -> int:
    from aaal_flight.log.reader import recover
    try:
        info = recover(args.log)
    except (FileNotFoundError, OSError) as exc:
        return _fail(exc)
    if args.json:
        print(json.dumps(info))
    elif info["cut"] is None:
        print(f"{info['path']}: whole ({info['messages']} messages), left as it is")
    else:
        print(f"{info['path']}: rewritten with {info['messages']} messages "
              f"(cut: {info['cut']}); the original is {info['path']}.cut")
    return 0
