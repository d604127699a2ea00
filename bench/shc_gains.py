"""SHC gain choice: the slowest closed-loop root over the carrier band, and the gain search.

Run from the repository root: ``.venv/bin/python bench/shc_gains.py [--search] [--json]``.
The velocity loop with the plant ``1/s``, the attitude lag ``1/(τs + 1)`` and one harmonic
at Ω has the characteristic polynomial (docs/compensators.md §2)

    τs⁵ + s⁴ + (τΩ² + k)s³ + (Ω² + k_I + k_c)s² + kΩ²s + k_I Ω²,   k = k_v + K_ω,

with ``k_I = min(k_i_max, κ_I·Ω)`` and ``k_c = min(k_c_max, κ_c·Ω)`` (SHCConfig.gains). The
figure of merit is the decay of the slowest root per radian of the carrier's motion,
``|Re s|/Ω`` (e-folds per radian), and its worst case over Ω ∈ [0.3, 3] rad/s for τ = 0 and
τ = 0.1 s. Without flags: the table for the SHCConfig defaults; ``--search`` also scans
K_ω, κ_c, k_c_max and κ_I = k_i_max on a grid and prints the best sets.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aaal_flight.core.shc import SHCConfig  # noqa: E402

K_V = 3.0  # the controller's velocity.k_v_per_s default
TAUS = (0.0, 0.1)
BAND = np.linspace(0.3, 3.0, 28)
TABLE_OMEGAS = (0.3, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0)


def slowest_root(omega: float, k_i: float, k_c: float, k: float, tau: float) -> float:
    """Real part (1/s) of the slowest root of the loop polynomial above."""
    w2 = omega * omega
    return float(max(np.roots([tau, 1.0, tau * w2 + k, w2 + k_i + k_c, k * w2,
                               k_i * w2]).real))


def gains(cfg: SHCConfig, omega: float) -> tuple[float, float]:
    k_i, k_c = SHCConfig(**{**cfg.__dict__, "omegas_rad_s": (omega,)}).gains()
    return k_i, k_c[0]


def worst_decay(cfg: SHCConfig) -> float:
    """min over the band and both lags of |Re s_slowest| / Ω (e-folds per radian)."""
    k = K_V + cfg.k_omega_per_s
    return min(-slowest_root(w, *gains(cfg, w), k, tau) / w for w in BAND for tau in TAUS)


def table(cfg: SHCConfig) -> list[dict[str, float]]:
    k = K_V + cfg.k_omega_per_s
    rows = []
    for w in TABLE_OMEGAS:
        k_i, k_c = gains(cfg, w)
        r = {tau: slowest_root(w, k_i, k_c, k, tau) for tau in TAUS}
        rows.append({"omega_rad_s": w, "k_i": k_i, "k_c": k_c, "root_tau0": r[0.0],
                     "root_tau01": r[0.1],
                     "periods_per_efold_tau01": w / (2 * np.pi * -r[0.1])})
    return rows


def search() -> list[dict[str, float]]:
    base = SHCConfig()
    out = []
    for k_om, slope, cmax, ki in itertools.product((0.0, 0.5, 1.0, 1.5, 2.0),
                                                   (2.0, 3.0, 4.0, 5.0),
                                                   (4.0, 6.0, 8.0, 10.0), (1.0, 2.0)):
        cfg = SHCConfig(**{**base.__dict__, "k_omega_per_s": k_om, "k_c_slope_per_s": slope,
                           "k_c_max_per_s2": cmax, "k_i_slope_per_s": ki,
                           "k_i_max_per_s2": ki})
        out.append({"k_omega_per_s": k_om, "k_c_slope_per_s": slope, "k_c_max_per_s2": cmax,
                    "k_i": ki, "worst_efolds_per_rad": worst_decay(cfg)})
    out.sort(key=lambda r: -r["worst_efolds_per_rad"])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--search", action="store_true", help="scan the gains, print the best")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    cfg = SHCConfig()
    res: dict[str, object] = {
        "defaults": {"k_omega_per_s": cfg.k_omega_per_s, "k_c_slope_per_s": cfg.k_c_slope_per_s,
                     "k_c_max_per_s2": cfg.k_c_max_per_s2, "k_i_slope_per_s": cfg.k_i_slope_per_s,
                     "k_i_max_per_s2": cfg.k_i_max_per_s2},
        "worst_efolds_per_rad": worst_decay(cfg), "table": table(cfg)}
    if args.search:
        res["search_top"] = search()[:10]
    if args.json:
        print(json.dumps(res))
        return 0
    d = res["defaults"]
    print("SHCConfig defaults: " + ", ".join(f"{k} = {v:g}" for k, v in d.items()))
    print(f"worst decay over Ω ∈ [0.3, 3], τ ∈ {{0, 0.1}}: {res['worst_efolds_per_rad']:.3f} "
          "e-folds per radian")
    print(f"{'Ω':>5} {'k_I':>5} {'k_c':>5} {'root τ=0.1':>11} {'root τ=0':>9} "
          f"{'periods/e-fold':>15}")
    for r in res["table"]:
        print(f"{r['omega_rad_s']:5.2f} {r['k_i']:5.2f} {r['k_c']:5.2f} {r['root_tau01']:11.3f} "
              f"{r['root_tau0']:9.3f} {r['periods_per_efold_tau01']:15.2f}")
    if args.search:
        print("best gain sets (worst e-folds per radian):")
        for r in res["search_top"]:
            print(f"  {r['worst_efolds_per_rad']:.3f}  K_ω = {r['k_omega_per_s']:g}, "
                  f"κ_c = {r['k_c_slope_per_s']:g}, k_c_max = {r['k_c_max_per_s2']:g}, "
                  f"κ_I = k_i_max = {r['k_i']:g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
