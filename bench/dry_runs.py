#!/usr/bin/env python3
"""Repeatability of the dry run: the thesis' arena conditions, each several times.

Rows: mocap source at ω = 0.6 and 1.0 rad/s with each of PO, SHC and AHC (KF estimator), and the
camera source at ω = 0.5 rad/s with the KF (SHC). Each row is flown ``--repeat`` times over real
MAVLink + Zenoh against the stub world (``aaal_flight.harness.dry_run``), one after the other.
``--camera-table`` flies instead the camera source at ω = 1.0, 1.5 and 2.0 rad/s with the
benchmark's best camera method (harmonic + AHC with camera-aware acquisition, the settings of
``configs/camera_only.toml`` and of Table 2's acquisition rows).

    .venv/bin/python bench/dry_runs.py [--repeat 3] [--camera-table] [--json] [--log-dir DIR]

``--json`` prints a list of objects: ``source``, ``compensator``, ``omega_rad_s``, ``runs``,
``landed``, ``landing_time_s`` (list), ``touchdown_error_m`` (list), ``max_tilt_deg`` (list),
``reasons`` (list), ``stub_dropped_s`` (list: simulated time the stub world skipped because it
was starved of CPU; a run with more than 0.1 s says little about the app, as ``aaal dry-run``
warns), ``foreign_cores`` (list: the cores other work took beside each run,
``aaal_flight.harness.machine_load``; past 0.1 the run is flagged the same way).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import sys
import tempfile

from aaal_flight.harness.dry_run import DryRunOptions, dry_run
from aaal_flight.sim.tables import ACQUISITION

# (source, estimator, compensator, ω, overrides)
ROWS = [("mocap", "kf", "po", 0.6, ()), ("mocap", "kf", "shc", 0.6, ()),
        ("mocap", "kf", "ahc", 0.6, ()), ("mocap", "kf", "po", 1.0, ()),
        ("mocap", "kf", "shc", 1.0, ()), ("mocap", "kf", "ahc", 1.0, ()),
        ("camera", "kf", "shc", 0.5, ())]
CAMERA_TABLE = [("camera", "harmonic", "ahc", w, ACQUISITION) for w in (1.0, 1.5, 2.0)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs of each row (default 3)")
    ap.add_argument("--camera-table", action="store_true",
                    help="the camera rows at 1.0/1.5/2.0 rad/s with the best camera method")
    ap.add_argument("--json", action="store_true",
                    help="print a JSON list, one object per row: source, compensator, omega_rad_s, "
                    "landed, and per run landing_time_s, reasons, foreign_cores, ...")
    ap.add_argument("--log-dir", default=None,
                    help="keep every run's flight log here (default: a temporary directory)")
    args = ap.parse_args(argv)
    out = []
    with (contextlib.nullcontext(args.log_dir) if args.log_dir
          else tempfile.TemporaryDirectory()) as logs:
        for source, est, comp, omega, over in (CAMERA_TABLE if args.camera_table else ROWS):
            row = {"source": source, "compensator": comp, "estimator": est,
                   "omega_rad_s": omega, "runs": args.repeat, "landed": 0,
                   "landing_time_s": [], "touchdown_error_m": [], "max_tilt_deg": [],
                   "reasons": [], "stub_dropped_s": [], "foreign_cores": []}
            for k in range(args.repeat):
                res = asyncio.run(dry_run(DryRunOptions(source=source, compensator=comp,
                                                        estimator=est, omega_rad_s=omega,
                                                        overrides=tuple(over),
                                                        log_dir=logs)))
                f = res.flight
                row["landed"] += int(f.landed)
                row["landing_time_s"].append(f.landing_time_s)
                row["touchdown_error_m"].append(f.touchdown_error_m)
                row["max_tilt_deg"].append(round(f.max_tilt_deg, 1))
                row["reasons"].append(f.reason)
                dropped = round(float(res.stub.get("dropped_s") or 0.0), 2)
                row["stub_dropped_s"].append(dropped)
                foreign = None if res.machine is None else round(res.machine.foreign_cores, 2)
                row["foreign_cores"].append(foreign)
                print(f"[{source} {comp} ω={omega}] run {k + 1}: {f.reason} "
                      f"(stub skipped {dropped:g} s; others took {foreign} cores)",
                      file=sys.stderr, flush=True)
            out.append(row)
            if not args.json:
                lt = [f"{x:.2f}" for x in row["landing_time_s"] if x is not None]
                te = [f"{x:.3f}" for x in row["touchdown_error_m"] if x is not None]
                print(f"{source:6s} {est:8s} {comp:4s} ω={omega:3.1f}: "
                      f"landed {row['landed']}/{args.repeat}"
                      f"  landing time {', '.join(lt)} s  touchdown error {', '.join(te)} m  "
                      f"max tilt {row['max_tilt_deg']} deg  "
                      f"stub skipped {row['stub_dropped_s']} s  "
                      f"others took {row['foreign_cores']} cores", flush=True)
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
