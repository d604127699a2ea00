"""Speed-up of ``aaal grid`` with 1 and 2 local workers, and the per-cell cost of the Dask path.

Run from the repository root: ``.venv/bin/python bench/grid_scaling.py [--json]``.
One run measures the same grid (the quick scenario with mocap sensing and the KF, so every seed
is a different landing) four ways: local processes with 1 worker and with 2, and a Dask
``LocalCluster`` started here (loopback, processes) with 1 worker and with 2, each ``--repeat``
times in turn. Pools and clusters are started and warmed before the clock runs; the clock
covers the grid only; figures are medians over the repeats. Reported:

* **speed-up** = wall(1 local worker) / wall(2 local workers), target ≥ 1.7 on 2 cores, and
  the same with the other agents' load taken out: 2 · busy(2) / busy(1), where *busy* is the
  share of worker time spent inside landings (a landing slowed by a busy core is not the
  executor's doing);
* **per-cell overhead** of a path = (workers × wall − Σ in-cell landing time) / cells: the
  time a worker spends per cell outside the landing (pickling, queueing, the idle tail); the
  Dask figure minus the local one is what the cluster path costs per cell;
* **dispatch per cell**: the same, for cells that do no landing (``echo_cell``, a few hundred):
  the path's own cost, free of the landing times that the machine's load stretches;
* the CPU time of one Table 2 camera landing, for the cluster estimate in docs/benchmark.md;
* whether every path gave the same rows (the machine columns aside);
* the load averages before and after (other agents share the cores: a loaded machine lowers
  the speed-up, it does not change the rows).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aaal_flight.sim import grid  # noqa: E402
from aaal_flight.sim.executor import DaskExecutor, Executor, LocalExecutor  # noqa: E402
from mocap.base.tomlconf import apply_overrides, read_toml  # noqa: E402

SCENARIO = ROOT / "scenarios" / "quick.toml"
NOISY = ['sensing.kind="mocap"', 'controller.estimator.kind="kf"']


def timed(cells: list[grid.Cell], ex: Executor) -> tuple[float, list[dict]]:
    t0 = time.perf_counter()
    run = grid.run_grid(cells, ex, cell_fn=cpu_cell)
    wall = time.perf_counter() - t0
    if run.interrupted or any(r is None for r in run.rows):
        raise SystemExit("grid_scaling: the grid did not finish")
    return wall, [r for r in run.rows if r is not None]


def cpu_cell(cell: grid.Cell) -> dict:
    """``run_cell`` with the CPU seconds the worker spent on it (``cpu_s``, not a row column)."""
    t0 = time.process_time()
    row = grid.run_cell(cell)
    return {**row, "cpu_s": time.process_time() - t0}


def echo_cell(cell: grid.Cell) -> dict:
    """No landing: what a path costs per cell by itself (the cell and a row through it)."""
    return {**cell.labels(), **dict.fromkeys(grid.FIGURES), "error": None}


def dispatch_s(ex: Executor, cells: list[grid.Cell]) -> float:
    """Worker time per cell of ``echo_cell``: the path's own overhead, free of landing time."""
    t0 = time.perf_counter()
    grid.run_grid(cells, ex, cell_fn=echo_cell)
    return (time.perf_counter() - t0) * ex.workers / len(cells)


def camera_cpu_s() -> float:
    """CPU seconds of one Table 2 camera landing (ω 1.5, the acquisition row), in-process."""
    from aaal_flight.sim.grid import Cell, run_cell
    from aaal_flight.sim.tables import TABLES

    spec = TABLES[2]
    row = next(r for r in spec.rows if r.variant == "acquisition")
    table = apply_overrides(read_toml(spec.scenario), [*row.settings(),
                                                       "carrier.omega_rad_s=1.5"])
    t0 = time.process_time()
    run_cell(Cell(table, str(spec.scenario), (), 1))
    return time.process_time() - t0


def figures(name: str, workers: int, wall: float, in_cell: float, cells: int,
            walls: list[float]) -> dict:
    """Medians over the repeats; ``busy`` = the share of worker time spent in landings."""
    return {"path": name, "workers": workers, "wall_s": wall, "walls_s": walls,
            "cells": cells, "in_cell_s": in_cell, "per_cell_s": wall * workers / cells,
            "overhead_per_cell_s": (workers * wall - in_cell) / cells,
            "busy": in_cell / (workers * wall)}


def comparable(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in grid.MACHINE_COLUMNS} for r in rows]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--omegas", default="0.5:2.0:0.25",
                    help="carrier.omega_rad_s as LO:HI:STEP (default 0.5:2.0:0.25)")
    ap.add_argument("--seeds", default="1-4", help="seeds A-B (default 1-4)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each path (default 3)")
    ap.add_argument("--no-camera", action="store_true",
                    help="skip the CPU time of one camera landing (for the estimate)")
    ap.add_argument("--no-dask", action="store_true", help="local processes only")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()

    table = apply_overrides(read_toml(SCENARIO), NOISY)
    cells = grid.make_cells(table, str(SCENARIO),
                            [grid.parse_param(f"carrier.omega_rad_s={args.omegas}")],
                            grid.parse_seeds(args.seeds))
    paths: dict[tuple[str, int], Executor] = {}
    with contextlib.ExitStack() as stack:
        for n in (1, 2):
            paths["local", n] = stack.enter_context(LocalExecutor(n))
        if not args.no_dask:
            import dask
            from distributed import LocalCluster

            stack.enter_context(dask.config.set({"distributed.scheduler.allowed-failures": 1}))
            for n in (1, 2):
                cluster = stack.enter_context(LocalCluster(
                    n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                    dashboard_address=None))
                paths["dask", n] = stack.enter_context(DaskExecutor(cluster.scheduler_address))
        for (_, n), ex in paths.items():
            grid.run_grid(cells[:n], ex)  # each worker imports the simulator before the clock
        load_before = os.getloadavg()
        echo = cells * max(1, 400 // len(cells))
        dispatch = {k: statistics.median(dispatch_s(ex, echo) for _ in range(3))
                    for k, ex in paths.items()}
        walls: dict[tuple[str, int], list[float]] = {k: [] for k in paths}
        in_cell: dict[tuple[str, int], list[float]] = {k: [] for k in paths}
        cpu: dict[tuple[str, int], list[float]] = {k: [] for k in paths}
        rows_of: dict[tuple[str, int], list[dict]] = {}
        order = list(paths)
        for rep in range(args.repeat):
            # the order turns every repeat, so a load change does not favour one path
            for key in order[rep % len(order):] + order[:rep % len(order)]:
                wall, rows = timed(cells, paths[key])
                walls[key].append(wall)
                in_cell[key].append(sum(r["wall_time_s"] or 0.0 for r in rows))
                cpu[key].append(sum(r.pop("cpu_s") for r in rows))
                rows_of[key] = rows
                print(f"{key[0]} {key[1]}: {wall:.2f} s", file=sys.stderr)
        load_after = os.getloadavg()
    runs = [figures(k[0], k[1], statistics.median(walls[k]), statistics.median(in_cell[k]),
                    len(cells), walls[k])
            | {"dispatch_per_cell_s": dispatch[k],
               "cpu_per_cell_s": statistics.median(cpu[k]) / len(cells)} for k in paths]
    t_cam = None if args.no_camera else camera_cpu_s()
    by = {(r["path"], r["workers"]): r for r in runs}
    ref = comparable(rows_of["local", 1])
    out = {
        "cells": len(cells), "scenario": str(SCENARIO.relative_to(ROOT)),
        "overrides": NOISY, "omegas": args.omegas, "seeds": args.seeds,
        "cpu_count": os.cpu_count(), "loadavg_before": list(load_before),
        "loadavg_after": list(load_after), "runs": runs,
        "repeat": args.repeat,
        "speedup_local_2_vs_1": by["local", 1]["wall_s"] / by["local", 2]["wall_s"],
        # what the executor achieves when a landing costs the same with 1 and 2 workers: the
        # speed-up with the other agents' load on the cores taken out
        "speedup_local_2_vs_1_busy": 2 * by["local", 2]["busy"] / by["local", 1]["busy"],
        "same_rows": all(comparable(v) == ref for v in rows_of.values()),
        "landed": sum(1 for r in rows_of["local", 1] if r["landed"]),
    }
    if not args.no_dask:
        out["speedup_dask_2_vs_1"] = by["dask", 1]["wall_s"] / by["dask", 2]["wall_s"]
        out["speedup_dask_2_vs_1_busy"] = 2 * by["dask", 2]["busy"] / by["dask", 1]["busy"]
        out["dask_extra_overhead_per_cell_s"] = (by["dask", 2]["overhead_per_cell_s"]
                                                 - by["local", 2]["overhead_per_cell_s"])
        out["dask_extra_dispatch_per_cell_s"] = (by["dask", 2]["dispatch_per_cell_s"]
                                                 - by["local", 2]["dispatch_per_cell_s"])
    out["quick_cpu_per_cell_s"] = by["local", 1]["cpu_per_cell_s"]
    out["camera_cpu_per_cell_s"] = t_cam
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"grid: {len(cells)} landings of {out['scenario']} ({', '.join(NOISY)}), "
          f"ω {args.omegas} × seeds {args.seeds}; {out['landed']} landed")
    print(f"load average (1/5/15 min) before {load_before[0]:.2f}/{load_before[1]:.2f}/"
          f"{load_before[2]:.2f}, after {load_after[0]:.2f}/{load_after[1]:.2f}/"
          f"{load_after[2]:.2f} on {os.cpu_count()} cores")
    print(f"medians of {args.repeat} repeats (order turned each repeat)")
    print(f"{'path':<6}{'workers':>8}{'wall s':>9}{'s/cell':>9}{'in-cell s':>11}"
          f"{'busy':>7}{'overhead ms/cell':>18}{'dispatch ms/cell':>18}{'CPU s/cell':>12}")
    for r in runs:
        print(f"{r['path']:<6}{r['workers']:>8}{r['wall_s']:>9.2f}{r['per_cell_s']:>9.3f}"
              f"{r['in_cell_s']:>11.2f}{r['busy']:>7.2f}"
              f"{1000 * r['overhead_per_cell_s']:>18.1f}"
              f"{1000 * r['dispatch_per_cell_s']:>18.2f}{r['cpu_per_cell_s']:>12.3f}")
    print(f"speed-up local 2 vs 1 workers: {out['speedup_local_2_vs_1']:.2f} (target >= 1.7); "
          f"{out['speedup_local_2_vs_1_busy']:.2f} with the cores' other load taken out")
    if not args.no_dask:
        print(f"speed-up dask 2 vs 1 workers: {out['speedup_dask_2_vs_1']:.2f}; "
              f"{out['speedup_dask_2_vs_1_busy']:.2f} with the other load taken out")
        print(f"Dask path, extra overhead per cell vs local processes: "
              f"{1000 * out['dask_extra_overhead_per_cell_s']:.1f} ms in the grid, "
              f"{1000 * out['dask_extra_dispatch_per_cell_s']:.2f} ms without landings")
    if t_cam is not None:
        print(f"CPU per landing: quick (mocap, KF) {out['quick_cpu_per_cell_s']:.3f} s; "
              f"Table 2 camera (acquisition row, ω 1.5) {t_cam:.2f} s")
    print(f"same rows on every path: {'yes' if out['same_rows'] else 'NO'}")
    return 0 if out["same_rows"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
