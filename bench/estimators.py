"""Carrier estimators: per-call cost and harmonic response (amplitude ratio, phase lag).

Run from the repository root: ``.venv/bin/python bench/estimators.py [--json]``.
Prints, for KF, AISE, the constant-acceleration KF (AISE with input estimation off) and the
delay-compensated motion KFs of issue 10 (``ca``: Singer/CA, ``harmonic``: estimated ω), the
median and p99 time of one ``update`` + one ``estimate`` call; on a circle (R = 1 m, 30 Hz,
5 mm noise) at ω = 0.5, 1, 2 rad/s the amplitude ratio and lag of the velocity and
acceleration estimates vs truth at the measurement times; and the lag the *controller* sees
(measurements 50 ms late, estimate asked for "now" at 100 Hz; cross-correlation of estimated
vs true carrier velocity), ``cl_w1``/``cl_w2``. These are figures to quote, not tests.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aaal_flight.core.types import TargetMeasurement  # noqa: E402
from aaal_flight.estimation.aise import AISE, AISEConfig  # noqa: E402
from aaal_flight.estimation.kf import KalmanFilter, KFConfig  # noqa: E402
from aaal_flight.estimation.motion_kf import MotionKF, MotionKFConfig  # noqa: E402
from aaal_flight.estimation.passthrough import Passthrough  # noqa: E402
from tests.aaal_flight.estimation.harmonic import closed_loop_lag, harmonic_figures  # noqa: E402

MAKERS = {
    "kf": lambda: KalmanFilter(KFConfig()),
    "aise": lambda: AISE(AISEConfig()),
    "ca_kf": lambda: AISE(AISEConfig(input_estimation=False)),
    "passthrough": Passthrough,
    "motion_ca": lambda: MotionKF(MotionKFConfig()),
    "motion_harmonic": lambda: MotionKF(MotionKFConfig(model="harmonic")),
}


def per_call_us(make, n: int = 3000) -> dict[str, float]:
    est = make()
    rng = np.random.default_rng(0)
    ys = rng.normal(0.0, 1.0, (n, 3))
    samples = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        m = TargetMeasurement(t_meas_s=i / 30, p_enu_m=ys[i])
        t0 = clock()
        est.update(m)
        est.estimate(i / 30 + 0.05)
        samples[i] = clock() - t0
    s = samples[n // 10:] / 1000.0
    return {"median_us": float(np.median(s)), "p99_us": float(np.percentile(s, 99))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print a JSON list of records")
    ap.add_argument("--duration-s", type=float, default=40.0, help="harmonic run length")
    args = ap.parse_args()
    rows = []
    for name, make in MAKERS.items():
        row: dict = {"estimator": name, **per_call_us(make)}
        if name != "passthrough":
            for w in (0.5, 1.0, 2.0):
                f = harmonic_figures(make, w, duration_s=args.duration_s)
                for k in ("v", "a"):
                    r = f[k]
                    row[f"{k}_w{w}"] = {"amplitude_ratio": round(r.amplitude_ratio, 3),
                                        "lag_ms": round(r.lag_s * 1000, 1),
                                        "phase_lag_deg": round(np.degrees(r.phase_lag_rad), 1),
                                        "rms_error": round(r.rms_error, 3)}
            for w in (1.0, 2.0):
                c = closed_loop_lag(make, w, duration_s=args.duration_s)
                row[f"cl_w{w:g}"] = {"v_lag_ms": round(c["v_lag_s"] * 1000, 1),
                                     "v_rms_m_s": round(c["v_rms_m_s"], 3),
                                     "p_rms_m": round(c["p_rms_m"], 4)}
        rows.append(row)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    for row in rows:
        print(f"{row['estimator']:12s} update+estimate median {row['median_us']:6.1f} us, "
              f"p99 {row['p99_us']:6.1f} us")
        for key, r in row.items():
            if key.startswith("cl_"):
                print(f"    {key:7s} controller sees: v lag {r['v_lag_ms']:6.1f} ms  "
                      f"v rms {r['v_rms_m_s']:.3f} m/s  p rms {r['p_rms_m']:.4f} m")
            elif isinstance(r, dict) and not (row["estimator"] == "kf"
                                              and key.startswith("a_")):
                print(f"    {key:7s} amplitude {r['amplitude_ratio']:.3f}  "
                      f"lag {r['lag_ms']:7.1f} ms ({r['phase_lag_deg']:6.1f} deg)  "
                      f"rms {r['rms_error']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
