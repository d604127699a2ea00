#!/usr/bin/env python3
"""The camera dry run under load: does the carrier estimate stay quiet, does it land?

Flies ``--runs`` camera dry runs (``aaal dry-run --source camera``, KF + SHC, ω = 0.5 rad/s by
default), ``--parallel`` of them at once as separate processes: on this 2-core machine each
dry run (stub world + app + carrier) takes about half a core, so 3 at once leaves the machine
loaded and 6 at once oversubscribes it about 1.5 times. ``--set`` passes flight-config
overrides to every run (``--set camera.state_wait_s=0`` places detections with the attitude
held from before the capture time, as the app did before it waited for the bracketing sample).

Per run: landed, reason, max tilt, the carrier-velocity estimate's tick-to-tick noise (RMS of
|Δv̂_t| over the 100 Hz ticks; a quiet estimate is ~0.02 m/s, the oscillating mode of a held
attitude 0.4–0.8 m/s), and the share of detections placed with a held attitude.

    .venv/bin/python bench/camera_timing.py [--runs 6] [--parallel 2] [--set K=V] [--json]

``--json`` prints one object: ``runs`` (a list of per-run objects with the keys above:
``landed``, ``reason``, ``max_tilt_deg``, ``v_t_noise_m_s``, ``held_frac``, ``landing_time_s``,
``stub_dropped_s``)
and ``landed``, ``of``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from aaal_flight.log.writer import read_ticks


def _start(log_dir: Path, omega: float, sets: list[str]) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "aaal_flight", "dry-run", "--source", "camera",
           "--estimator", "kf", "--omega-rad-s", str(omega), "--log-dir", str(log_dir),
           "--no-report", "--json"]
    for s in sets:
        cmd += ["--set", s]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def _measure(proc: subprocess.Popen) -> dict:
    out, _ = proc.communicate(timeout=600)
    lines = out.strip().splitlines()
    if not lines:
        return {"landed": False, "reason": f"dry run exited {proc.returncode} with no summary",
                "max_tilt_deg": None, "v_t_noise_m_s": None, "held_frac": None,
                "landing_time_s": None, "stub_dropped_s": None}
    d = json.loads(lines[-1])
    noise = None
    if d.get("ticks", 0) > 1:  # a run that failed before offboard has no ticks
        ticks = read_ticks(d["log_dir"])
        vt = np.column_stack([ticks["v_t_x"], ticks["v_t_y"]])
        noise = float(np.sqrt(np.mean(np.sum(np.diff(vt, axis=0) ** 2, axis=1))))
    c = d.get("source_counters", {})
    det = c.get("frames_detected", 0)
    return {"landed": d["landed"], "reason": d["reason"],
            "stub_dropped_s": d.get("stub", {}).get("dropped_s"),
            "landing_time_s": d["landing_time_s"],
            "max_tilt_deg": round(d["max_tilt_deg"], 1) if d.get("ticks", 0) > 1 else None,
            "v_t_noise_m_s": None if noise is None else round(noise, 3),
            "held_frac": round(c.get("frames_state_held", 0) / det, 3) if det else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--parallel", type=int, default=2, help="dry runs flown at once")
    ap.add_argument("--omega-rad-s", type=float, default=0.5)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="flight-config override for every run (repeatable)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.runs < 1 or args.parallel < 1:
        ap.error("--runs and --parallel must be at least 1")
    runs: list[dict] = []
    with tempfile.TemporaryDirectory() as logs:
        k = 0
        while k < args.runs:
            batch = [_start(Path(logs) / f"r{k + i}", args.omega_rad_s, args.set)
                     for i in range(min(args.parallel, args.runs - k))]
            for proc in batch:
                r = _measure(proc)
                k += 1
                runs.append(r)
                print(f"run {k}/{args.runs}: {r['reason']}", file=sys.stderr, flush=True)
                if not args.json:
                    print(f"  landed={r['landed']!s:5s} max tilt {r['max_tilt_deg']} deg  "
                          f"v̂_t noise {r['v_t_noise_m_s']} m/s  held {r['held_frac']}  "
                          f"stub dropped {r['stub_dropped_s']} s", flush=True)
    landed = sum(r["landed"] for r in runs)
    if args.json:
        print(json.dumps({"runs": runs, "landed": landed, "of": len(runs),
                          "parallel": args.parallel, "set": args.set}))
    else:
        noise = [r["v_t_noise_m_s"] for r in runs if r["v_t_noise_m_s"] is not None]
        tilt = [r["max_tilt_deg"] for r in runs if r["max_tilt_deg"] is not None]
        starved = sum((r["stub_dropped_s"] or 0.0) > 0.1 for r in runs)
        print(f"landed {landed}/{len(runs)} ({args.parallel} at once"
              f"{', ' + ' '.join(args.set) if args.set else ''})"
              + (f"; v̂_t noise median {np.median(noise):.3f} max {max(noise):.3f} m/s; max tilt "
                 f"{max(tilt):.1f} deg" if noise else "")
              + f"; stub starved (> 0.1 s dropped) in {starved}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
