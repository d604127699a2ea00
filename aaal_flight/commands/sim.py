"""``aaal sim SCENARIO``: one simulated landing, its result and optionally its plots."""

from __future__ import annotations

import argparse
import json

from aaal_flight.resources import arg_type


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=arg_type("scenario"),
                   help="scenario: a TOML file, or the name of a shipped one (quick, "
                        "table1_ideal, … : see scenarios/)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key, e.g. --set carrier.omega_rad_s=1.2 (repeatable)")


def register(subparsers) -> None:
    p = subparsers.add_parser("sim", help="simulate one landing of a scenario",
                              description="Simulate one landing; exit code 0 when it lands.")
    add_scenario_args(p)
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--plot", metavar="DIR", default=None,
                   help="write logic_state.png, top_view.png, tracking_error.png into DIR")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from aaal_flight.sim.runner import run_landing
    from aaal_flight.sim.scenario import load_scenario

    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    scn = load_scenario(args.scenario, overrides)
    result = run_landing(scn, record=args.plot is not None)
    out = result.to_json()
    if args.plot is not None:
        from aaal_flight.sim.plots import write_plots
        out["plots"] = [str(p) for p in write_plots(result, scn, args.plot)]
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{scn.name}: {result.outcome.value}")
        if result.landed:
            print(f"  landing time     {result.landing_time_s:.2f} s")
        if result.touchdown_error_m is not None:
            print(f"  planar error     {result.touchdown_error_m:.3f} m at q = 2")
            print(f"  relative v_z     {result.touchdown_vz_m_s:+.2f} m/s at q = 2")
        print(f"  max tilt         {result.max_tilt_deg:.1f} deg")
        print(f"  simulated        {result.end_time_s:.2f} s in {result.wall_time_s:.2f} s "
              f"({result.real_time_factor:.0f}x real time)")
        for p in out.get("plots", []):
            print(f"  plot             {p}")
    return 0 if result.landed else 1
