"""Time one ``advance`` + ``estimate`` of each internal-model compensator (SHC, AHC).

Prints the median and p99 in µs over many calls at a fixed 100 Hz dt (cached matrices) and
with a jittery dt (matrices rebuilt every call). ``--json`` prints a list of objects with
``compensator``, ``dt``, ``median_us``, ``p99_us``. Not a test: run it on purpose and quote it.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from aaal_flight.core.ahc import AHC, AHCConfig
from aaal_flight.core.shc import SHC, SHCConfig
from aaal_flight.core.velocity_layer import VelocityLayer, VelocityLayerConfig

VELOCITY = VelocityLayer(VelocityLayerConfig())  # the controller's default γ_v


def _time(comp, dts: np.ndarray, rng: np.random.Generator) -> tuple[float, float]:
    es = rng.normal(scale=0.3, size=(len(dts), 3))
    xs = np.zeros(3)
    out = np.empty(len(dts))
    clock = time.perf_counter_ns
    for i, dt in enumerate(dts):
        e = es[i]
        t0 = clock()
        comp.advance(float(dt), e, xs)
        comp.estimate(e)
        out[i] = clock() - t0
    return float(np.median(out)) / 1e3, float(np.percentile(out, 99)) / 1e3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(1)
    rows = []
    makers = {"shc": lambda: SHC(SHCConfig(omegas_rad_s=(1.0,)), VELOCITY),
              "shc-2harm": lambda: SHC(SHCConfig(omegas_rad_s=(1.0, 2.0)), VELOCITY),
              "ahc": lambda: AHC(AHCConfig(), VELOCITY)}
    for name, make in makers.items():
        for kind, dts in (("fixed", np.full(args.calls, 0.01)),
                          ("jitter", rng.uniform(0.008, 0.012, args.calls))):
            med, p99 = _time(make(), dts, rng)
            rows.append({"compensator": name, "dt": kind, "median_us": round(med, 2),
                         "p99_us": round(p99, 2)})
    if args.json:
        print(json.dumps(rows))
    else:
        for r in rows:
            print(f"{r['compensator']:10s} dt={r['dt']:6s} median {r['median_us']:6.2f} µs"
                  f"  p99 {r['p99_us']:6.2f} µs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
