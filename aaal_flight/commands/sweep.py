"""``aaal sweep SCENARIO --param KEY --lo A --hi B``: the largest value that still lands."""

from __future__ import annotations

import argparse
import json

from aaal_flight.commands.sim import add_scenario_args
from aaal_flight.sim.executor import add_executor_args


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep", help="largest value of one parameter at which the landing succeeds",
        description="Bisection on one scenario key; a value counts only when its neighbour "
                    "value − tol lands too. With N workers each round probes N/2 values with "
                    "their neighbours at once. Progress on stderr.")
    add_scenario_args(p)
    p.add_argument("--param", required=True, help="scenario key, e.g. carrier.omega_rad_s")
    p.add_argument("--lo", type=float, required=True, help="lowest value tried")
    p.add_argument("--hi", type=float, required=True, help="highest value tried")
    p.add_argument("--tol", type=float, default=0.05, help="resolution (default 0.05)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    add_executor_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from aaal_flight.sim.executor import make_executor
    from aaal_flight.sim.progress import FractionBar
    from aaal_flight.sim.scenario import scenario_from_table
    from aaal_flight.sim.sweep import sweep
    from mocap.base.tomlconf import apply_overrides, read_toml

    table = apply_overrides(read_toml(args.scenario), args.overrides)
    scenario_from_table(table, source=args.scenario)  # refuse a bad file before any run
    with make_executor(args) as ex, FractionBar(1) as bar:
        res = sweep(table, args.param, args.lo, args.hi, args.tol, source=args.scenario,
                    executor=ex, progress=bar.part(0))
    if args.json:
        print(json.dumps(res.to_json()))
    elif res.best_value is None:
        print(f"{args.param}: no landing at {args.lo:g} (confirmed) — nothing lands in range")
    else:
        t = f", landing in {res.landing_time_s:.2f} s" if res.landing_time_s else ""
        print(f"{args.param}: largest landing value {res.best_value:.3f} "
              f"(±{args.tol:g}, range [{args.lo:g}, {args.hi:g}]){t}")
    return 0 if res.best_value is not None else 1
