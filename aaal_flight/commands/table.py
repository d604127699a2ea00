"""``aaal table 1|2``: rerun a thesis table, ours beside the thesis' values and ω_phys."""

from __future__ import annotations

import argparse
import json
import sys

from aaal_flight.resources import arg_type
from aaal_flight.sim.executor import add_executor_args


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "table", help="rerun thesis Table 1 or 2 (max carrier ω per controller)",
        description="For every row, sweep carrier.omega_rad_s for the largest ω that lands "
                    "(see aaal sweep) and print it beside the thesis value and ω_phys. The "
                    "rows' sweeps run at once on the shared workers.")
    p.add_argument("number", type=int, choices=(1, 2), help="thesis table number")
    p.add_argument("--scenario", default=None, type=arg_type("scenario"),
                   help="scenario file or shipped name (default: the table's)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key for every row (repeatable)")
    p.add_argument("--lo", type=float, default=0.2, help="lowest ω tried (default 0.2)")
    p.add_argument("--hi", type=float, default=None, help="highest ω tried (default 1.05·ω_phys)")
    p.add_argument("--tol", type=float, default=0.05, help="ω resolution (default 0.05)")
    p.add_argument("--envelope", action="store_true",
                   help="also sweep every corner of the plant envelope (aaal_flight/sim/"
                        "envelope.py) and report each row's worst corner")
    p.add_argument("--json", action="store_true", help="print the rows as a JSON list")
    add_executor_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import concurrent.futures as cf

    from aaal_flight.sim.envelope import CornerResult, row_landings, run_envelope
    from aaal_flight.sim.executor import make_executor
    from aaal_flight.sim.progress import FractionBar
    from aaal_flight.sim.scenario import scenario_from_table
    from aaal_flight.sim.sweep import CellFailed, sweep
    from aaal_flight.sim.tables import TABLES
    from mocap.base.tomlconf import apply_overrides, read_toml
    from mocap.scene.trajectory import omega_max_rad_s

    spec = TABLES[args.number]
    path = args.scenario or str(spec.scenario)
    base = apply_overrides(read_toml(path), args.overrides)
    tables = []
    for row in spec.rows:  # refuse bad input before anything runs
        table = apply_overrides(base, list(row.settings()))
        tables.append((table, scenario_from_table(table, source=path)))

    def one_row(i: int, ex, bar: FractionBar) -> dict:
        row, target = spec.rows[i], spec.targets_max_omega_rad_s[i]
        table, scn = tables[i]
        w_phys = omega_max_rad_s(scn.carrier.radius_m, scn.follower.tilt_max_deg,
                                 scn.follower.g_m_s2)
        hi = args.hi if args.hi is not None else round(1.05 * w_phys, 2)
        error = None
        try:
            # the rows share the workers: each probes as many values as its share allows
            res = sweep(table, "carrier.omega_rad_s", args.lo, hi, args.tol, source=path,
                        executor=ex, progress=bar.part(i),
                        points=max(1, ex.workers // (2 * len(spec.rows))))
        except CellFailed as exc:
            # a row whose controller part is not built yet must not hide the other rows
            error = str(exc)
            bar.part(i)(1.0, f"{row.label} failed")
            print(f"{row.label}: row failed to run: {error}", file=sys.stderr)
            res = None
        out = {
            "estimator": row.estimator, "compensator": row.compensator,
            "variant": row.variant, "overrides": list(row.overrides),
            "max_omega_rad_s": None if res is None else res.best_value,
            "landing_time_s": None if res is None else res.landing_time_s,
            "thesis_max_omega_rad_s": row.thesis_max_omega_rad_s,
            "thesis_landing_time_s": row.thesis_landing_time_s,
            "target_max_omega_rad_s": target,
            "meets_target": (res is not None and res.best_value is not None
                             and res.best_value >= target),
            "omega_phys_rad_s": w_phys, "tol_rad_s": args.tol,
            "sensing": scn.sensing.kind, "scenario": path, "error": error,
        }
        # the closing speed at the max ω and the landing time at the thesis' ω (issue 17)
        out.update(row_landings(table, None if res is None else res.best_value,
                                row.thesis_max_omega_rad_s, path))
        if args.envelope and res is not None:
            env = run_envelope(table, scn, args.lo, hi, args.tol, source=path, executor=ex,
                               nominal=CornerResult("nominal", res.best_value,
                                                    res.landing_time_s))
            out.update(env.to_json())
        return out

    # the thread pool outside the executor: on Ctrl-C the executor is closed first, which
    # ends the rows' threads instead of waiting for their sweeps
    with (cf.ThreadPoolExecutor(len(spec.rows)) as threads, make_executor(args) as ex,
          FractionBar(len(spec.rows), desc=f"table {args.number}") as bar):
        futs = [threads.submit(one_row, i, ex, bar) for i in range(len(spec.rows))]
        rows = [f.result() for f in futs]
    if args.json:
        print(json.dumps(rows))
        return 0
    print(spec.title)
    print(f"{'filter':<9}{'comp.':<6}{'ω ours':>8}{'t ours':>8}{'ω thesis':>10}{'t thesis':>10}"
          f"{'target':>8}{'ω_phys':>8}")
    for r in rows:
        w = "-" if r["max_omega_rad_s"] is None else f"{r['max_omega_rad_s']:.2f}"
        t = "-" if r["landing_time_s"] is None else f"{r['landing_time_s']:.2f}"
        tt = "-" if r["thesis_landing_time_s"] is None else f"{r['thesis_landing_time_s']:.2f}"
        tw = ("-" if r["thesis_max_omega_rad_s"] is None
              else f"{r['thesis_max_omega_rad_s']:.2f}")
        mark = "" if r["meets_target"] else "  (misses target)"
        if r["error"]:
            mark = f"  (not run: {r['error']})"
        comp = r["compensator"].upper() + ("*" if r["variant"] else "")
        vz = r.get("touchdown_vz_m_s")
        mark += "" if vz is None else f"  vz {vz:+.2f}"
        if "envelope_worst_corner" in r:
            ww = r["envelope_worst_omega_rad_s"]
            mark += f"  worst corner {r['envelope_worst_corner']}: " + (
                "-" if ww is None else f"{ww:.2f}")
        print(f"{r['estimator'].upper():<9}{comp:<6}{w:>8}{t:>8}"
              f"{tw:>10}{tt:>10}{r['target_max_omega_rad_s']:>8.2f}"
              f"{r['omega_phys_rad_s']:>8.2f}{mark}")
    print(f"ω in rad/s (resolution {args.tol:g}), t = landing time in s at that ω, "
          "vz = closing speed at q = 2 there (m/s, negative down)")
    variants = sorted({r["variant"] for r in rows if r["variant"]})
    for v in variants:
        print(f"* {v}: {', '.join(next(r for r in rows if r['variant'] == v)['overrides'])}")
    return 0
