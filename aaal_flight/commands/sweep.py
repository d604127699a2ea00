"""``aaal sweep SCENARIO --param KEY --lo A --hi B``: the largest value that still lands."""

from __future__ import annotations

import argparse
import json
import sys

from aaal_flight.commands.sim import add_scenario_args


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep", help="largest value of one parameter at which the landing succeeds",
        description="Bisection on one scenario key; a value counts only when its neighbour "
                    "value − tol lands too. Progress on stderr; uses both cores.")
    add_scenario_args(p)
    p.add_argument("--param", required=True, help="scenario key, e.g. carrier.omega_rad_s")
    p.add_argument("--lo", type=float, required=True, help="lowest value tried")
    p.add_argument("--hi", type=float, required=True, help="highest value tried")
    p.add_argument("--tol", type=float, default=0.05, help="resolution (default 0.05)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: 2)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import concurrent.futures as cf

    from aaal_flight.sim.scenario import scenario_from_table
    from aaal_flight.sim.sweep import default_jobs, progress_bar, sweep
    from mocap.base.tomlconf import apply_overrides, read_toml

    table = apply_overrides(read_toml(args.scenario), args.overrides)
    scenario_from_table(table, source=args.scenario)  # refuse a bad file before any run
    jobs = args.jobs or default_jobs()
    with cf.ProcessPoolExecutor(jobs) if jobs > 1 else _NoPool() as pool:
        res = sweep(table, args.param, args.lo, args.hi, args.tol, source=args.scenario,
                    pool=pool, progress=progress_bar(sys.stderr))
    if args.json:
        print(json.dumps(res.to_json()))
    elif res.best_value is None:
        print(f"{args.param}: no landing at {args.lo:g} (confirmed) — nothing lands in range")
    else:
        t = f", landing in {res.landing_time_s:.2f} s" if res.landing_time_s else ""
        print(f"{args.param}: largest landing value {res.best_value:.3f} "
              f"(±{args.tol:g}, range [{args.lo:g}, {args.hi:g}]){t}")
    return 0 if res.best_value is not None else 1


class _NoPool:
    def __enter__(self):
        return None

    def __exit__(self, *exc) -> None:
        return None
