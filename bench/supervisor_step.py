"""Time one ``Supervisor.step`` (safety supervisor tick) in three regimes.

``healthy``: fresh data, a tilted command that the limiter shapes now and then; ``faults``:
stale data, fence conflict and aborts (the fallback path); ``garbage``: NaN/Inf/zero
quaternions in the command and state. Inputs are built before timing; the figure is the
step alone. Prints median and p99 in µs; ``--json`` prints a list of objects with
``regime``, ``calls``, ``median_us``, ``p99_us``. Not a test: run it on purpose and quote it.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from safety.config import SafetyConfig
from safety.messages import SupervisorInput
from safety.supervisor import Supervisor


def _inputs(regime: str, n: int, rng: np.random.Generator) -> list[SupervisorInput]:
    out = []
    for i in range(n):
        t = 10.0 + 0.02 * i
        a = 0.3 * math.sin(0.01 * i)
        cmd = np.array([math.cos(a), math.sin(a), 0.0, 0.0])
        p, v, q = np.array([0.5, 0.0, 1.5]), rng.normal(scale=0.2, size=3), np.array(
            [1.0, 0.0, 0.0, 0.0])
        t_pose = t
        if regime == "faults":
            p = np.array([2.2, 0.0, 1.5])
            v = np.array([1.5, 0.0, 0.0])
            t_pose = t - 0.3 * (i % 4)
        elif regime == "garbage":
            cmd = rng.choice([np.array([np.nan, 0, 0, 1.0]), np.zeros(4),
                              np.array([1e300, 1e300, 0, 0]), cmd])
            v = rng.choice([v, np.array([np.inf, 0, 0])])
        out.append(SupervisorInput(
            t_s=t, p_enu_m=p, v_enu_m_s=v, q_wxyz=q, cmd_q_wxyz=cmd,
            cmd_thrust_norm=0.5 + 0.2 * math.sin(0.02 * i), cmd_t_s=t, t_pose_s=t_pose,
            t_telemetry_s=t, t_attitude_s=t, t_heartbeat_s=t, t_flight_mode_s=t,
            battery_frac=0.9, armed=(i % 500) != 499))
    return out


def _time(regime: str, n: int, rng: np.random.Generator) -> tuple[float, float]:
    sup = Supervisor(SafetyConfig())
    inputs = _inputs(regime, n, rng)
    ns = np.empty(n)
    clock = time.perf_counter_ns
    for i, inp in enumerate(inputs):
        t0 = clock()
        sup.step(inp)
        ns[i] = clock() - t0
    return float(np.median(ns)) / 1e3, float(np.percentile(ns, 99)) / 1e3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000, help="ticks per regime")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(1)
    rows = []
    for regime in ("healthy", "faults", "garbage"):
        med, p99 = _time(regime, args.calls, rng)
        rows.append({"regime": regime, "calls": args.calls, "median_us": round(med, 2),
                     "p99_us": round(p99, 2)})
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(f"{'regime':<10} {'calls':>7} {'median µs':>10} {'p99 µs':>8}")
        for r in rows:
            print(f"{r['regime']:<10} {r['calls']:>7} {r['median_us']:>10.2f} "
                  f"{r['p99_us']:>8.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
