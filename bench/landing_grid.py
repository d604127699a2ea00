"""Landing outcomes of table rows over a grid of carrier rates × seeds (the bisection's check).

Run from the repository root: ``.venv/bin/python bench/landing_grid.py [--json]``.
A bisection (``aaal table``) reports one number per row, but camera landings are not monotone
in ω: one failure below the true limit ends the search early, one lucky success above it
extends it. This script runs every (ω, seed) of a grid for the chosen rows of a thesis table
and prints, per row, the outcome of each landing and the share landed — the figure to compare
two versions of the controller by. Rows are named by their label (``aaal table`` prints
them), e.g. ``"HARMONIC+SHC (acquisition)"``; ``--set`` applies to every row after the row's own
overrides (so it can also undo one of them). Progress on stderr; both cores.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aaal_flight.sim.runner import SimResult, run_landing  # noqa: E402
from aaal_flight.sim.scenario import ScenarioConfig, scenario_from_table  # noqa: E402
from aaal_flight.sim.sweep import default_jobs, progress_bar  # noqa: E402
from aaal_flight.sim.tables import TABLES, TableRow  # noqa: E402
from mocap.base.tomlconf import apply_overrides, read_toml  # noqa: E402

DEFAULT_ROWS = ("HARMONIC+SHC (acquisition)", "HARMONIC+AHC (acquisition)")


def _land(scn: ScenarioConfig) -> SimResult:
    return run_landing(scn, record=False)


def _list_of(kind: type, what: str):
    def parse(text: str) -> list:
        try:
            return [kind(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected comma-separated {what}, got {text!r}") from None
    return parse


_floats = _list_of(float, "numbers")
_ints = _list_of(int, "integers")


def _find_rows(number: int, labels: list[str]) -> list[TableRow]:
    rows = {r.label: r for r in TABLES[number].rows}
    unknown = [lab for lab in labels if lab not in rows]
    if unknown:
        raise SystemExit(f"landing_grid: no row {unknown[0]!r} in table {number}; its rows: "
                         + ", ".join(repr(k) for k in rows))
    return [rows[lab] for lab in labels]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", type=int, choices=sorted(TABLES), default=2,
                    help="thesis table whose scenario and rows are used (default 2)")
    ap.add_argument("--row", dest="rows", action="append", default=None, metavar="LABEL",
                    help=f"row label, repeatable (default: {', '.join(DEFAULT_ROWS)})")
    ap.add_argument("--omegas", type=_floats,
                    default=_floats("1.0,1.2,1.4,1.5,1.6,1.7,1.8,1.9,2.0,2.1,2.2,2.3,2.4,2.5"),
                    help="carrier rates in rad/s, comma-separated (default 1.0…2.5)")
    ap.add_argument("--seeds", type=_ints, default=[1, 2, 3, 4],
                    help="scenario seeds, comma-separated (default 1,2,3,4)")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="scenario override for every row (repeatable)")
    ap.add_argument("--jobs", type=int, default=None, help="worker processes (default: 2)")
    ap.add_argument("--json", action="store_true", help="print the rows as a JSON list")
    args = ap.parse_args()

    spec = TABLES[args.table]
    rows = _find_rows(args.table, args.rows or list(DEFAULT_ROWS))
    base = read_toml(spec.scenario)
    cells = [(row, w, seed) for row in rows for w in args.omegas for seed in args.seeds]
    scns = []
    for row, w, seed in cells:  # config errors surface here, before any landing runs
        table = apply_overrides(base, [*row.settings(), *args.overrides,
                                       f"carrier.omega_rad_s={w!r}", f"seed={seed}"])
        scns.append(scenario_from_table(table, source=str(spec.scenario)))
    show = progress_bar(sys.stderr)
    results: list[SimResult] = []
    with cf.ProcessPoolExecutor(args.jobs or default_jobs()) as pool:
        for r in pool.map(_land, scns):
            results.append(r)
            show(len(results) / len(scns), f"{len(results)}/{len(scns)} landings")

    out = []
    for row in rows:
        mine = [(w, s, r) for (rw, w, s), r in zip(cells, results, strict=True) if rw is row]
        out.append({
            "row": row.label, "overrides": list(row.overrides) + list(args.overrides),
            "landed": sum(r.landed for _, _, r in mine), "runs": len(mine),
            "cells": [{"omega_rad_s": w, "seed": s, "outcome": r.outcome.name.lower(),
                       "landing_time_s": r.landing_time_s,
                       "touchdown_error_m": r.touchdown_error_m} for w, s, r in mine],
        })
    if args.json:
        print(json.dumps(out))
        return 0
    for rec in out:
        print(f"{rec['row']}: landed {rec['landed']}/{rec['runs']}")
        by_w: dict[float, list[str]] = {}
        for c in rec["cells"]:
            o = "landed" if c["outcome"] == "landed" else c["outcome"]
            by_w.setdefault(c["omega_rad_s"], []).append(o)
        for w, outs in by_w.items():
            n = sum(o == "landed" for o in outs)
            fails = ", ".join(sorted({o for o in outs if o != "landed"}))
            print(f"  ω {w:4.2f}: {n}/{len(outs)}" + (f"  ({fails})" if fails else ""))
    if args.overrides:
        print("with: " + ", ".join(args.overrides))
    return 0


if __name__ == "__main__":
    sys.exit(main())
