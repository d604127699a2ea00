"""``aaal faults``: the fault-injection matrix against the stub world (docs/faults.md)."""

from __future__ import annotations

import argparse
import asyncio
import json


def register(subparsers) -> None:
    from aaal_flight.harness.faults.catalogue import FAULTS
    names = [f.name for f in FAULTS]
    p = subparsers.add_parser(
        "faults", help="inject each fault in q = 0 and q = 1 of a dry run and check the reaction",
        description="One dry run per row (stub world, carrier, follower app in its own "
        "process); each fault is injected when the controller first reports the row's q. A "
        "row passes when the expected action is observed within its time bound, the vehicle "
        "ends disarmed on the ground or holding, and the flight log is complete. Exit 0 when "
        "every row passed. Faults: " + ", ".join(names))
    p.add_argument("--only", nargs="+", choices=names, metavar="NAME", default=None,
                   help="run only these faults")
    p.add_argument("--q", type=int, choices=(0, 1), default=None,
                   help="only this logic state (default both)")
    p.add_argument("--ci", action="store_true",
                   help="the CI subset only (one row per injection mechanism, ~2 min)")
    p.add_argument("--log-dir", default="logs/faults", help="where the rows' logs go")
    p.add_argument("--json", action="store_true",
                   help="print a JSON list of row objects (fault, q, expected_action, "
                   "observed_action, reaction_time_s, passed, ...)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from aaal_flight.harness.faults.catalogue import CI_ROWS, FAULTS, FAULTS_BY_NAME
    from aaal_flight.harness.faults.runner import MatrixOptions, run_matrix
    faults = ([FAULTS_BY_NAME[n] for n in args.only] if args.only else list(FAULTS))
    qs = [args.q] if args.q is not None else [0, 1]
    rows = [(f, q) for f in faults for q in qs if q in f.qs]
    if args.ci:
        rows = [(f, q) for f, q in rows if (f.name, q) in CI_ROWS]

    from aaal_flight.sim.progress import landing_bar
    # one bar over the rows, the row's step beside it; silent when stderr is not a terminal
    with landing_bar(len(rows), "faults") as bar:
        failed = 0

        def done(r) -> None:
            nonlocal failed
            failed += not r.passed
            bar.update(1)
            bar.set_postfix_str(f"{failed} failed", refresh=True)

        rows = asyncio.run(run_matrix(rows, MatrixOptions(log_dir=args.log_dir),
                                      lambda text: bar.set_description_str(text[:40]), done))
    if args.json:
        print(json.dumps([r.as_dict() for r in rows]))
    else:
        print(f"{'fault':20s} {'q':>1s}  {'expected':44s} {'observed':18s} {'t [s]':>6s} "
              f"{'bound':>5s}  {'end state':20s} {'log':4s} result")
        for r in rows:
            t = f"{r.reaction_time_s:.3f}" if r.reaction_time_s is not None else "-"
            print(f"{r.fault:20s} {r.q:1d}  {r.expected_action[:44]:44s} "
                  f"{r.observed_action[:18]:18s} {t:>6s} {r.time_bound_s:5.2f}  "
                  f"{r.end_state[:20]:20s} {'ok' if r.log_complete else 'BAD':4s} "
                  f"{'PASS' if r.passed else 'FAIL: ' + '; '.join(r.problems)}")
    return 0 if rows and all(r.passed for r in rows) else 1
