"""A grid of landings: every cell of params × seeds (× plant corners) is one landing.

The result is a tidy table, one row per landing: the varied keys, the plant corner (with
``--envelope``), the seed, the outcome and the figures of ``aaal sim --json``
(:meth:`aaal_flight.sim.runner.SimResult.to_json`). A cell's row depends only on the base
scenario, its overrides and its seed (the scenario seed makes every random number), so the
same grid gives the same rows on any executor (:mod:`aaal_flight.sim.executor`), any number of
workers and in any order; only ``wall_time_s`` and ``real_time_factor`` are measurements of
the machine. A cell that cannot be run (an exception, a worker that died twice) becomes an
*error row*: outcome ``error`` and the reason in ``error``.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aaal_flight.resources import MissingExtra
from aaal_flight.sim.executor import Executor, ExecutorClosed

# The figures of ``aaal sim --json``, in its order (``scenario`` first).
FIGURES = ("scenario", "landed", "outcome", "reason", "landing_time_s", "end_time_s",
           "touchdown_error_m", "touchdown_vz_m_s", "max_tilt_deg", "wall_time_s",
           "real_time_factor", "safety_reasons")
# Columns that measure the machine, not the landing: excluded when comparing two runs.
MACHINE_COLUMNS = ("wall_time_s", "real_time_factor")


@dataclass(frozen=True)
class Param:
    """One varied scenario key and its values, in order."""

    key: str
    values: tuple[Any, ...]


def _number(text: str) -> int | float:
    try:
        return int(text)
    except ValueError:
        return float(text)


def parse_param(text: str) -> Param:
    """``KEY=LO:HI:STEP`` (both ends included) or ``KEY=V1,V2,...`` (numbers or words)."""
    key, sep, spec = text.partition("=")
    key = key.strip()
    if not sep or not key or not spec.strip():
        raise ValueError(f"--param {text!r}: expected KEY=LO:HI:STEP or KEY=V1,V2,...")
    if ":" in spec:
        parts = spec.split(":")
        try:
            lo, hi, step = (_number(p.strip()) for p in parts) if len(parts) == 3 else ((),) * 3
        except ValueError:
            lo = hi = step = None
        if not all(isinstance(v, int | float) for v in (lo, hi, step)):
            raise ValueError(f"--param {text!r}: LO:HI:STEP must be three numbers")
        if not (math.isfinite(lo) and math.isfinite(hi) and step > 0 and hi >= lo):
            raise ValueError(f"--param {text!r}: expected LO <= HI and STEP > 0")
        n = int(math.floor((hi - lo) / step + 1e-9)) + 1
        if n > 100_000:
            raise ValueError(f"--param {text!r}: {n} values, more than 100000")
        whole = all(isinstance(v, int) for v in (lo, hi, step))
        values = tuple(lo + j * step if whole else round(lo + j * step, 9) for j in range(n))
        return Param(key, values)
    values = []
    for item in spec.split(","):
        item = item.strip()
        if not item:
            continue
        try:
            values.append(_number(item))
        except ValueError:
            values.append(item)
    if not values:
        raise ValueError(f"--param {text!r}: no values")
    return Param(key, tuple(values))


def parse_seeds(text: str) -> tuple[int, ...]:
    """``A-B`` (both included), ``A,B,C`` or ``A``."""
    try:
        if "-" in text.strip().lstrip("-"):
            a, b = text.split("-")
            seeds = tuple(range(int(a), int(b) + 1))
        else:
            seeds = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ValueError(f"--seeds {text!r}: expected A-B, A,B,C or A (integers)") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"--seeds {text!r}: expected one or more seeds >= 0")
    return seeds


def toml_value(v: Any) -> str:
    """The TOML text of a grid value for a ``KEY=VALUE`` override."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    return json.dumps(str(v))  # a TOML basic string


@dataclass(frozen=True)
class Cell:
    """One landing of the grid: the base scenario with its corner, point and seed."""

    table: dict[str, Any]
    source: str
    point: tuple[tuple[str, Any], ...]
    seed: int
    corner: str | None = None  # None: the grid has no corners
    corner_overrides: tuple[str, ...] = ()

    def overrides(self) -> list[str]:
        # the grid's own keys after the corner's, so a varied key wins over a corner
        return [*self.corner_overrides, *(f"{k}={toml_value(v)}" for k, v in self.point),
                f"seed={self.seed}"]

    def labels(self) -> dict[str, Any]:
        out: dict[str, Any] = dict(self.point)
        if self.corner is not None:
            out["corner"] = self.corner
        out["seed"] = self.seed
        return out


def make_cells(table: dict[str, Any], source: str, params: Sequence[Param],
               seeds: Sequence[int], corners: dict[str, tuple[str, ...]] | None = None
               ) -> list[Cell]:
    """The product, corners outermost, then the params in order, seeds innermost."""
    corner_items: list[tuple[str | None, tuple[str, ...]]] = (
        list(corners.items()) if corners else [(None, ())])
    cells = []
    for (name, extra), values in itertools.product(
            corner_items, itertools.product(*(p.values for p in params))):
        point = tuple(zip((p.key for p in params), values, strict=True))
        cells.extend(Cell(table, source, point, s, name, extra) for s in seeds)
    return cells


def check_cells(cells: Sequence[Cell]) -> None:
    """Refuse a bad key or value before any landing runs: every corner and every value of
    every key is built once (not the whole product), errors name the key."""
    from aaal_flight.sim.scenario import scenario_from_table
    from mocap.base.tomlconf import apply_overrides

    seen: set[tuple[Any, ...]] = set()
    for c in cells:
        for item in (("corner", c.corner), *(("p", kv) for kv in c.point)):
            if item in seen:
                continue
            seen.add(item)
            scenario_from_table(apply_overrides(c.table, c.overrides()), source=c.source)


def run_cell(cell: Cell) -> dict[str, Any]:
    """One landing (in a worker): the cell's labels and the figures of ``aaal sim --json``."""
    from aaal_flight.sim.runner import run_landing
    from aaal_flight.sim.scenario import scenario_from_table
    from mocap.base.tomlconf import apply_overrides

    scn = scenario_from_table(apply_overrides(cell.table, cell.overrides()), source=cell.source)
    fig = run_landing(scn, record=False).to_json()
    fig["safety_reasons"] = ";".join(fig["safety_reasons"])  # type: ignore[arg-type]
    return {**cell.labels(), **{k: fig[k] for k in FIGURES}, "error": None}


def error_row(cell: Cell, error: str) -> dict[str, Any]:
    row: dict[str, Any] = {**cell.labels(), **dict.fromkeys(FIGURES), "error": error}
    row.update(landed=False, outcome="error", reason=error, safety_reasons="")
    return row


def columns(cell: Cell) -> list[str]:
    return [*cell.labels(), *FIGURES, "error"]


@dataclass
class GridRun:
    rows: list[dict[str, Any] | None]  # in cell order; None: not run (interrupted)
    interrupted: bool = False

    @property
    def done(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r is not None]


def run_grid(cells: Sequence[Cell], executor: Executor,
             on_row: Callable[[dict[str, Any]], None] | None = None,
             cell_fn: Callable[[Cell], dict[str, Any]] = run_cell) -> GridRun:
    """Every cell on ``executor``; Ctrl-C stops the grid and keeps the rows done."""
    run = GridRun([None] * len(cells))
    try:
        for r in executor.imap(cell_fn, cells):
            row = r.value if r.ok else error_row(cells[r.index], str(r.error))
            run.rows[r.index] = row
            if on_row is not None:
                on_row(row)
    except (KeyboardInterrupt, ExecutorClosed):
        run.interrupted = True
        executor.close(cancel=True)
    return run


def summarize(cells: Sequence[Cell], run: GridRun) -> list[dict[str, Any]]:
    """Per cell group (every label but the seed): landed share, median landing time."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for c, row in zip(cells, run.rows, strict=True):
        labels = c.labels()
        del labels["seed"]
        key = tuple(labels.items())
        groups.setdefault(key, [])
        if row is not None:
            groups[key].append(row)
    out = []
    for key, rows in groups.items():
        times = [r["landing_time_s"] for r in rows if r["landed"]]
        outcomes: dict[str, int] = {}
        for r in rows:
            outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
        landed = len(times)
        out.append({**dict(key), "runs": len(rows), "landed": landed,
                    "landed_share": landed / len(rows) if rows else None,
                    "median_landing_time_s": statistics.median(times) if times else None,
                    "errors": outcomes.get("error", 0), "outcomes": outcomes})
    return out


class CsvSink:
    """Rows appended as they finish (a killed run keeps them); rewritten in cell order."""

    def __init__(self, path: Path, fieldnames: list[str]) -> None:
        self.path = path
        self.fieldnames = fieldnames
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = path.open("w", newline="")
        self._w = csv.DictWriter(self._fh, fieldnames)
        self._w.writeheader()

    def add(self, row: dict[str, Any]) -> None:
        self._w.writerow(row)
        self._fh.flush()

    def finish(self, rows: Sequence[dict[str, Any]]) -> None:
        self._fh.close()
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        with tmp.open("w", newline="") as fh:
            w = csv.DictWriter(fh, self.fieldnames)
            w.writeheader()
            w.writerows(rows)
        tmp.replace(self.path)


def write_parquet(path: Path, fieldnames: list[str], rows: Sequence[dict[str, Any]]) -> None:
    """The tidy table as Parquet; each column typed from its values (nulls allowed).
    Parquet is the ``cluster`` extra's (pyarrow): a flight computer does not carry it."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise MissingExtra("cluster", "pyarrow") from None

    def arrow_type(name: str) -> pa.DataType:
        vals = [r[name] for r in rows if r[name] is not None]
        if name in ("landed",) or (vals and all(isinstance(v, bool) for v in vals)):
            return pa.bool_()
        if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            return pa.int64()
        if name.endswith(("_s", "_m", "_deg", "_factor", "_m_s")) or (
                vals and all(isinstance(v, int | float) for v in vals)):
            return pa.float64()
        return pa.string()

    table = pa.table({n: pa.array([r[n] for r in rows], type=arrow_type(n))
                      for n in fieldnames})
    pq.write_table(table, path)


def out_paths(out: str) -> tuple[Path, Path]:
    """``--out FILE``: FILE.csv and FILE.parquet (a given .csv/.parquet suffix is dropped)."""
    p = Path(out)
    if p.suffix in (".csv", ".parquet"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".csv"), p.with_name(p.name + ".parquet")


def envelope_corners(table: dict[str, Any], source: str) -> dict[str, tuple[str, ...]]:
    """The plant corners of ``--envelope``: name → scenario overrides, ``nominal`` first.

    Issue 17 (the PX4-faithful plant) owns the list: when ``aaal_flight.sim.envelope``
    provides ``corners(scn) -> [(name, overrides), ...]`` it is used. Until then, the corners
    this plant has keys for, named as there: real mass ±25 % and hover thrust ±15 % unknown to
    the controller (the ``[controller.vehicle]`` model stays nominal), motor lag 20 and 80 ms,
    and one combined corner (+25 % mass, 80 ms motors).
    """
    from aaal_flight.sim.scenario import scenario_from_table

    scn = scenario_from_table(table, source=source)
    try:
        from aaal_flight.sim.envelope import corners  # type: ignore[import-not-found]
    except ImportError:
        pass
    else:
        return {name: tuple(over) for name, over in corners(scn)}
    f = scn.follower

    def mass(scale: float) -> tuple[str, ...]:
        # this plant's thrust is relative to its own weight: a heavier vehicle on the same
        # motors hovers at a higher command and has less thrust to spare
        return (f"follower.mass_kg={round(scale * f.mass_kg, 6)}",
                f"follower.hover_thrust_norm={round(min(1.0, scale * f.hover_thrust_norm), 6)}",
                f"follower.thrust_to_weight={round(f.thrust_to_weight / scale, 6)}")

    def hover(scale: float) -> tuple[str, ...]:
        return (f"follower.hover_thrust_norm={round(scale * f.hover_thrust_norm, 6)}",)

    return {
        "nominal": (),
        "motor_20ms": ("follower.thrust_tau_s=0.02",),
        "motor_80ms": ("follower.thrust_tau_s=0.08",),
        "mass_+25%": mass(1.25), "mass_-25%": mass(0.75),
        "hover_+15%": hover(1.15), "hover_-15%": hover(0.85),
        "combined": (*mass(1.25), "follower.thrust_tau_s=0.08"),
    }
