"""Landing outcomes of table rows over a grid of carrier rates × seeds (the bisection's check).

Run from the repository root: ``.venv/bin/python bench/landing_grid.py [--json]``.
A bisection (``aaal table``) reports one number per row, but camera landings are not monotone
in ω: one failure below the true limit ends the search early, one lucky success above it
extends it. This script runs every (ω, seed) of a grid for the chosen rows of a thesis table
and prints, per row, the outcome of each landing and the share landed — the figure to compare
two versions of the controller by. Rows are named by their label (``aaal table`` prints
them), e.g. ``"HARMONIC+SHC (acquisition)"``; ``--set`` applies to every row after the row's own
overrides (so it can also undo one of them). Each row is one call of ``aaal grid`` (its tidy
table is kept with ``--out DIR``); ``--jobs``/``--scheduler`` are passed on.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aaal_flight.sim.tables import TABLES, TableRow  # noqa: E402

DEFAULT_ROWS = ("HARMONIC+SHC (acquisition)", "HARMONIC+AHC (acquisition)")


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


def _float(text: str) -> float | None:
    return float(text) if text else None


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
    ap.add_argument("--jobs", default="auto", help="local worker processes (default: auto)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on an existing Dask cluster instead (see aaal grid --help)")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="keep each row's tidy table as DIR/row<N>.csv/.parquet")
    ap.add_argument("--json", action="store_true", help="print the rows as a JSON list")
    args = ap.parse_args()

    spec = TABLES[args.table]
    rows = _find_rows(args.table, args.rows or list(DEFAULT_ROWS))
    where = ["--scheduler", args.scheduler] if args.scheduler else ["--jobs", str(args.jobs)]
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        out_dir = Path(args.out) if args.out else Path(tmp)
        for i, row in enumerate(rows):
            sets = [a for s in [*row.settings(), *args.overrides] for a in ("--set", s)]
            base = out_dir / f"row{i}"
            cmd = [sys.executable, "-m", "aaal_flight", "grid", str(spec.scenario), *sets,
                   "--param", "carrier.omega_rad_s=" + ",".join(map(repr, args.omegas)),
                   "--seeds", ",".join(map(str, args.seeds)), "--out", str(base), "--json",
                   *where]
            print(f"{row.label}: aaal grid ... ({len(args.omegas) * len(args.seeds)} "
                  "landings)", file=sys.stderr)
            proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True, check=False)
            if proc.returncode not in (0, 1):  # 1: some cells are error rows, still a result
                raise SystemExit(f"landing_grid: aaal grid exited {proc.returncode} for "
                                 f"{row.label!r}")
            summary = json.loads(proc.stdout)
            with open(summary["csv"], newline="") as fh:
                cells = list(csv.DictReader(fh))
            out.append({
                "row": row.label, "overrides": list(row.overrides) + list(args.overrides),
                "landed": summary["landed"], "runs": summary["done"],
                "cells": [{"omega_rad_s": float(c["carrier.omega_rad_s"]),
                           "seed": int(c["seed"]), "outcome": c["outcome"],
                           "landing_time_s": _float(c["landing_time_s"]),
                           "touchdown_error_m": _float(c["touchdown_error_m"])}
                          for c in cells],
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
