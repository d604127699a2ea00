"""Phase and delay margins of the velocity loop with PO, SHC and AHC at the shipped gains.

Run from the repository root: ``.venv/bin/python bench/margins.py [--json] [--corners]
[--omegas 0.6,1.0,2.0,3.0]``. The loop is broken at u_a and measured in closed loop on the
simulated PX4 plant (aaal_flight/sim/margins.py; docs/control.md §10): a 0.3 m/s² sinusoid is
added to u_a_x while the follower holds synchronization over a pad at rest, at 16 frequencies
from 0.4 to 12 rad/s (low enough to see AHC's low-frequency crossover at Ω = 3). SHC's
internal model and AHC's (frozen) frequency sit at each operating ω. Targets: phase margin
≥ 45°, delay margin ≥ 60 ms on the nominal plant. ``--corners`` also measures every corner
of the plant envelope (aaal_flight/sim/envelope.py) at ω = 1 rad/s. ``--axis z`` breaks the
vertical loop instead (u_a_z: thrust, motors and delays, not the attitude loop).
Each point is a few seconds of simulated flight; the whole default run takes about a minute
per compensator here.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aaal_flight.sim.envelope import corners  # noqa: E402
from aaal_flight.sim.margins import measure_margins  # noqa: E402
from aaal_flight.sim.scenario import load_scenario, scenario_from_table  # noqa: E402
from mocap.base.tomlconf import apply_overrides, read_toml  # noqa: E402

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "table1_ideal.toml"
PM_TARGET_DEG = 45.0
DM_TARGET_S = 0.060


AXES = {"x": 0, "z": 2}


def _one(job: tuple[str, tuple[str, ...], str, float, str]) -> dict[str, object]:
    corner, overrides, comp, omega, axis = job
    scn = scenario_from_table(apply_overrides(read_toml(SCENARIO), list(overrides)),
                              source=f"{SCENARIO} [{corner}]")
    m = measure_margins(scn, comp, omega, axis=AXES[axis])
    pm, dm = m.phase_margin_deg, m.delay_margin_s
    return {"corner": corner, "compensator": comp, "omega_rad_s": omega, "axis": axis,
            **m.to_json(),
            "meets_targets": (pm is not None and dm is not None and pm >= PM_TARGET_DEG
                              and dm >= DM_TARGET_S)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--omegas", default="0.6,1.0,2.0,3.0",
                    help="operating ω (rad/s) of SHC's model and AHC's frozen ω (comma list)")
    ap.add_argument("--compensators", default="po,shc,ahc", help="comma list")
    ap.add_argument("--corners", action="store_true",
                    help="also every corner of the plant envelope, at ω = 1 rad/s")
    ap.add_argument("--axis", choices=sorted(AXES), default="x",
                    help="the loop broken at u_a_x (horizontal, default) or u_a_z (vertical)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = ap.parse_args()
    comps = args.compensators.split(",")
    omegas = [float(w) for w in args.omegas.split(",")]
    jobs = [("nominal", (), c, w, args.axis) for c in comps
            for w in (omegas if c != "po" else omegas[:1])]
    if args.corners:
        for name, ov in corners(load_scenario(SCENARIO))[1:]:
            jobs += [(name, ov, c, 1.0, args.axis) for c in comps]
    with cf.ProcessPoolExecutor(args.jobs) as ex:
        rows = list(ex.map(_one, jobs))
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'corner':<12}{'comp.':<6}{'ω op':>6}{'ω_c':>7}{'PM °':>7}{'DM ms':>7}  targets")
    for r in rows:
        wc, pm, dm = r["crossover_rad_s"], r["phase_margin_deg"], r["delay_margin_s"]
        print(f"{r['corner']:<12}{r['compensator'].upper():<6}{r['omega_rad_s']:>6.2f}"
              + ("      -      -      -" if wc is None else
                 f"{wc:>7.2f}{pm:>7.1f}{1000 * dm:>7.0f}")
              + ("  met" if r["meets_targets"] else "  missed"))
    print(f"targets: phase margin ≥ {PM_TARGET_DEG:g}°, delay margin ≥ {1000 * DM_TARGET_S:g} ms "
          f"(loop broken at u_a_{args.axis}, measured on the PX4 plant)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
