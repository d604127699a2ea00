"""The velocity loop's linear model, the one the gains were designed on (docs/control.md §10).

Run from the repository root: ``.venv/bin/python bench/loop_model.py [--json]``. Per
horizontal axis, in synchronization over a pad at rest, broken at u_a:

    L(s) = lead(s) · [(k_v + k_h) s + k_v k_h + C(s) e^{−s dt} (s + k_h)] · G(s) e^{−s T} / s²

with G(s) = e^{−0.086 s}/(1 + 0.074 s) fitted to the PX4 plant's measured u_a → acceleration
response (−9°, −26°, −43°, −70° at 1, 3, 5, 8 rad/s), T = 15 ms (EKF lag and half a control
step), the compensator one step late, and C the compensator linearised at the shipped
defaults: PO Γ(2s + L + k_v)/(s(s + L)); SHC K_ω + k_I/s + k_c s/(s² + Ω²); AHC with ω̂
frozen at Ω and a share f of its direct term kept,
(3p s² + (3p² − Ω²) s + p³)(s + k_v − (1 − f)3p)/(s(s² + Ω²)) − (1 − f)3p.
Prints the crossover, the phase margin (the smallest over the gain crossovers) and the delay
margin per compensator and Ω, and PO's tracking error R/|1 + L| on a 1 m circle at 1.2 rad/s.
The closed-loop measurement on the plant is bench/margins.py; the model reads 1–4° low.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aaal_flight.core.ahc import AHCConfig  # noqa: E402
from aaal_flight.core.po import POConfig  # noqa: E402
from aaal_flight.core.position_layer import PositionLayerConfig  # noqa: E402
from aaal_flight.core.shc import SHCConfig  # noqa: E402
from aaal_flight.core.velocity_layer import VelocityLayerConfig  # noqa: E402

W = np.geomspace(0.3, 30.0, 4000)
DT_S = 0.01


def loop(s: np.ndarray, comp: str, omega: float) -> np.ndarray:
    vel = VelocityLayerConfig()
    kv, kh = vel.k_v_per_s[0], PositionLayerConfig().k_h_per_s
    if comp == "po":
        po = POConfig()
        c = po.gamma_per_s2 * (2 * s + po.l_per_s + kv) / (s * (s + po.l_per_s))
    elif comp == "shc":
        shc = SHCConfig(omegas_rad_s=(omega,))
        k_i, (k_c,) = shc.gains()
        c = shc.k_omega_per_s + k_i / s + k_c * s / (s * s + omega ** 2)
    else:
        ahc = AHCConfig()
        p, cut = ahc.observer_pole_rad_s, (1.0 - ahc.feedthrough) * 3 * ahc.observer_pole_rad_s
        c = ((3 * p * s * s + (3 * p * p - omega ** 2) * s + p ** 3) * (s + kv - cut)
             / (s * (s * s + omega ** 2)) - cut)
    lead = (1 + vel.lead_s * s) / (1 + vel.lead_lag_s * s)
    g = np.exp(-0.086 * s) / (1 + 0.074 * s) * np.exp(-0.015 * s)
    return lead * ((kv + kh) * s + kv * kh + c * np.exp(-DT_S * s) * (s + kh)) * g / s ** 2


def margins(comp: str, omega: float) -> dict[str, float | None]:
    lv = loop(1j * W, comp, omega)
    mag, ph = np.abs(lv), np.unwrap(np.angle(lv))
    best = None
    for i in range(len(W) - 1):
        if mag[i] >= 1.0 > mag[i + 1]:
            pm = math.degrees(ph[i]) % 360.0 - 180.0
            if best is None or pm < best[1]:
                best = (float(W[i]), pm, math.radians(pm) / W[i] if pm > 0 else 0.0)
    if best is None:
        return {"crossover_rad_s": None, "phase_margin_deg": None, "delay_margin_s": None}
    return {"crossover_rad_s": best[0], "phase_margin_deg": best[1], "delay_margin_s": best[2]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = ap.parse_args()
    rows = [{"compensator": "po", "omega_rad_s": None, **margins("po", 1.0),
             "tracking_error_m_at_1_2": float(1 / abs(1 + loop(np.array([1.2j]), "po", 1.0)[0]))}]
    rows += [{"compensator": c, "omega_rad_s": w, **margins(c, w)}
             for c in ("shc", "ahc") for w in (0.6, 1.0, 2.0, 3.0)]
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'comp.':<6}{'Ω':>6}{'ω_c':>7}{'PM °':>7}{'DM ms':>7}  (modelled)")
    for r in rows:
        w = "-" if r["omega_rad_s"] is None else f"{r['omega_rad_s']:.1f}"
        print(f"{r['compensator'].upper():<6}{w:>6}{r['crossover_rad_s']:>7.2f}"
              f"{r['phase_margin_deg']:>7.1f}{1000 * r['delay_margin_s']:>7.0f}")
    print("PO tracking error on a 1 m circle at 1.2 rad/s: "
          f"{rows[0]['tracking_error_m_at_1_2']:.3f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
