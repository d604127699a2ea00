#!/usr/bin/env python3
"""Time of one controller step (measure + step) for every estimator × compensator pair.

Prints median and p99 in µs; ``--json`` prints a list of objects with ``estimator``,
``compensator``, ``variant`` ("" or "acquisition"), ``median_us``, ``p99_us``. The follower
state and the carrier measurements come from a recorded-like synthetic flight (follower
trailing a circling carrier), so every branch of the core (both logic modes, saturations) is
exercised. Target: ≤ 100 µs median, ≤ 300 µs p99 on the project machine. The last two rows
are Table 2's "acquisition" rows (harmonic estimator, camera-aware acquisition of
docs/control.md §9 with its view limit in every synchronization step: ``ACQUISITION`` in
``aaal_flight/sim/tables.py``).

    .venv/bin/python bench/step_time.py [--steps 20000] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from aaal_flight.core.config import CompensatorConfig, ControllerConfig, EstimatorConfig
from aaal_flight.core.types import FollowerState, TargetMeasurement
from aaal_flight.loop.build import make_controller
from aaal_flight.sim.tables import ACQUISITION
from mocap.base.tomlconf import apply_overrides, build

ESTIMATORS = ("ideal", "kf", "aise", "ca", "harmonic")
COMPENSATORS = ("po", "shc", "ahc")


def acquisition_config(estimator: str, compensator: str) -> ControllerConfig:
    """The controller of a Table 2 "acquisition" row (its scenario keys under ``controller.``)."""
    keys = [k.removeprefix("controller.") for k in ACQUISITION if k.startswith("controller.")]
    table = apply_overrides({"estimator": {"kind": estimator},
                             "compensator": {"kind": compensator}}, keys)
    return build(ControllerConfig, table, source="ACQUISITION")


def time_pair(estimator: str, compensator: str, steps: int, rng: np.random.Generator,
              variant: str = "") -> dict[str, float | str]:
    cfg = (acquisition_config(estimator, compensator) if variant == "acquisition" else
           ControllerConfig(compensator=CompensatorConfig(kind=compensator),
                            estimator=EstimatorConfig(kind=estimator)))
    ctl = make_controller(cfg)
    omega, dt = 1.0, 0.01
    samples = np.empty(steps)
    q_level = np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(steps):
        t = k * dt
        p_t = np.array([math.cos(omega * t), math.sin(omega * t), 1.0])
        v_t = np.array([-math.sin(omega * t), math.cos(omega * t), 0.0]) * omega
        lag = 0.5 * math.exp(-t / 20.0)  # trails, then closes: both logic modes
        p_f = p_t + np.array([lag, 0.0, 0.8 * lag + 0.2]) + rng.normal(0, 0.002, 3)
        meas = TargetMeasurement(t, p_t + rng.normal(0, 0.001, 3), v_t)
        fol = FollowerState(t, p_f, v_t + rng.normal(0, 0.02, 3), q_level)
        t0 = time.perf_counter_ns()
        ctl.measure(meas)
        ctl.step(fol)
        samples[k] = time.perf_counter_ns() - t0
    samples_us = samples[steps // 10:] / 1000.0  # drop warm-up
    return {"estimator": estimator, "compensator": compensator, "variant": variant,
            "median_us": round(float(np.median(samples_us)), 1),
            "p99_us": round(float(np.percentile(samples_us, 99)), 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20000, help="steps per pair (default 20000)")
    ap.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    rows = []
    pairs = [(est, comp, "") for est in ESTIMATORS for comp in COMPENSATORS]
    pairs += [("harmonic", "shc", "acquisition"), ("harmonic", "ahc", "acquisition")]
    for est, comp, variant in pairs:
        rows.append(time_pair(est, comp, args.steps, rng, variant))
        if not args.json:
            r = rows[-1]
            print(f"{est:8s} {comp:4s} {variant:11s} median {r['median_us']:7.1f} µs   "
                  f"p99 {r['p99_us']:7.1f} µs", flush=True)
    if args.json:
        json.dump(rows, sys.stdout, indent=1)
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
