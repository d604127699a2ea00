"""``aaal grid SCENARIO --param KEY=LO:HI:STEP ...``: every cell of a product is one landing."""

from __future__ import annotations

import argparse
import json
import sys

from aaal_flight.commands.sim import add_scenario_args
from aaal_flight.resources import MissingExtra
from aaal_flight.sim.executor import add_executor_args


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "grid", help="land every cell of params × seeds (× plant corners); tidy CSV + Parquet",
        description="Every cell of the product of the --param values, the seeds and (with "
                    "--envelope) the plant corners is one landing. Writes one row per landing "
                    "(the varied keys, corner, seed, outcome and the figures of aaal sim "
                    "--json) to FILE.csv as rows finish and FILE.parquet at the end, and "
                    "prints the landed share and median landing time per cell group. Ctrl-C "
                    "keeps the rows done. Exit 0 when every cell ran, 1 when some are error "
                    "rows, 130 when interrupted.")
    add_scenario_args(p)
    p.add_argument("--param", dest="params", action="append", default=[], required=True,
                   metavar="KEY=LO:HI:STEP",
                   help="a varied scenario key, both ends included, or KEY=V1,V2,... "
                        "(repeatable; the grid is the product)")
    p.add_argument("--seeds", default=None, metavar="A-B",
                   help="scenario seeds, A-B or A,B,C (default: the scenario's seed)")
    p.add_argument("--envelope", action="store_true",
                   help="also every plant corner of the envelope (nominal first)")
    p.add_argument("--out", default="grid", metavar="FILE",
                   help="write FILE.csv and FILE.parquet (default: grid)")
    p.add_argument("--json", action="store_true",
                   help="print the summary (per cell group) as one JSON object")
    add_executor_args(p)
    p.set_defaults(func=run)


def _fmt(v) -> str:
    if v is None:
        return "-"
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from aaal_flight.sim import grid
    from aaal_flight.sim.executor import make_executor
    from mocap.base.tomlconf import ConfigError, apply_overrides, read_toml

    table = apply_overrides(read_toml(args.scenario), args.overrides)
    try:
        params = [grid.parse_param(t) for t in args.params]
        seeds = (grid.parse_seeds(args.seeds) if args.seeds is not None
                 else (int(table.get("seed", 0)),))
    except ValueError as exc:
        raise ConfigError("command line", "--param/--seeds", str(exc)) from None
    keys = [p.key for p in params]
    if len(set(keys)) != len(keys) or "seed" in keys:
        raise ConfigError("command line", "--param", f"each key once and not seed (use "
                          f"--seeds), got {', '.join(keys)}")
    corners = grid.envelope_corners(table, args.scenario) if args.envelope else None
    cells = grid.make_cells(table, args.scenario, params, seeds, corners)
    grid.check_cells(cells)  # a bad key refuses the grid before any landing runs
    csv_path, parquet_path = grid.out_paths(args.out)
    fields = grid.columns(cells[0])
    sink = grid.CsvSink(csv_path, fields)
    with make_executor(args) as ex:
        print(f"aaal grid: {len(cells)} landings on {ex.describe()}", file=sys.stderr)
        # tqdm stays silent when stderr is not a terminal (disable=None)
        with tqdm(total=len(cells), unit="landing", file=sys.stderr, disable=None) as bar:
            def on_row(row) -> None:
                sink.add(row)
                bar.update(1)
            res = grid.run_grid(cells, ex, on_row=on_row)
    done = res.done
    sink.finish(done)
    try:
        grid.write_parquet(parquet_path, fields, done)
    except MissingExtra as exc:  # the CSV holds every row: say what is missing, go on
        print(f"aaal grid: no Parquet file: {exc}", file=sys.stderr)
        parquet_path = None
    groups = grid.summarize(cells, res)
    errors = sum(1 for r in done if r["outcome"] == "error")
    summary = {
        "scenario": args.scenario, "overrides": list(args.overrides),
        "params": {p.key: list(p.values) for p in params}, "seeds": list(seeds),
        "corners": None if corners is None else {k: list(v) for k, v in corners.items()},
        "executor": ex.describe(), "cells": len(cells), "done": len(done),
        "landed": sum(1 for r in done if r["landed"]), "errors": errors,
        "interrupted": res.interrupted, "csv": str(csv_path),
        "parquet": None if parquet_path is None else str(parquet_path),
        "groups": groups,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        keys = [k for k in groups[0] if k not in ("runs", "landed", "landed_share",
                                                   "median_landing_time_s", "errors",
                                                   "outcomes")]
        widths = [max(len(k), 8) for k in keys]
        print("  ".join(f"{k:>{w}}" for k, w in zip(keys, widths, strict=True))
              + f"  {'landed':>8}  {'t_med_s':>7}  other outcomes")
        for g in groups:
            other = ", ".join(f"{k} {n}" for k, n in sorted(g["outcomes"].items())
                              if k != "landed")
            print("  ".join(f"{_fmt(g[k]):>{w}}" for k, w in zip(keys, widths, strict=True))
                  + f"  {g['landed']:>4}/{g['runs']:<3}  {_fmt(g['median_landing_time_s']):>7}"
                  + f"  {other}")
        print(f"{summary['landed']}/{len(done)} landed"
              + (f", {errors} error rows" if errors else "")
              + (f"; interrupted after {len(done)}/{len(cells)}" if res.interrupted else "")
              + f"; rows in {csv_path}" + (f" and {parquet_path}" if parquet_path else ""))
    if res.interrupted:
        print("aaal grid: interrupted, the rows done are kept", file=sys.stderr)
        return 130
    return 1 if errors else 0
