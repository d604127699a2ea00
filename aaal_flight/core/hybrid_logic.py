"""Hybrid landing logic, seed eqs. (10)–(12) with the hysteresis Δ of its Figure 5.

Modes: q = 0 synchronization, q = 1 approach, q = 2 landed. With the planar error
ρ = ‖e_p⊥‖ and the vertical gap e_p3:

* 0 → 1 when ρ ≤ r_in = r_m − Δ/2 and e_p3 ≥ h_a (over the pad, and above it: C_1);
* 1 → 0 when ρ ≥ r_out = r_m + Δ/2 (it drifted off: synchronize again), or when the
  follower is below the pad's top by more than ``below_tolerance_m``;
* 1 → 2 when −below_tolerance_m ≤ e_p3 < h_a with ρ ≤ r_d = ``touchdown_radius_m`` (h_a is
  0.15 m in the thesis);
* 2 is final for a landing (the app cuts to land/disarm).

The thesis' C_2 (12) takes ρ ≤ r_m, the radius that ends synchronization (0.3 m). Here the
touchdown is committed only within r_d = 0.12 m: the pad's usable radius is 0.15 m (the
benchmark's ``PLANAR_ERROR_MAX_M``, the supervisor's ``touchdown_offset_max_m``), and ρ is
the *estimated* error, which trails the true one by up to a few centimetres at 2–3 m/s (the
follower's EKF lag). Between r_d and r_out below h_a the logic stays in q = 1, whose funnel
(``position_layer``) stops the descent and lifts the follower back toward h_a until it is
recentred: with C_2 at r_m, a
follower that reached h_a 0.15–0.3 m off the centre committed a touchdown off the pad
(docs/design-notes.md, "The touchdown radius").

A landing (1 → 2) also needs a *fresh* carrier measurement (no older than ``max_meas_age_s``):
with the pad out of view the estimate is dead reckoning, and a touchdown decided on it can be a
"ghost pad" metres away from the real one.

The band r_in < ρ < r_out keeps the current mode, so a planar error sitting on r_m cannot
make the mode chatter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mocap.base.tomlconf import positive

SYNC, APPROACH, LANDED = 0, 1, 2


@dataclass(frozen=True)
class LogicConfig:
    r_m_m: float = field(default=0.3, metadata=positive())
    delta_m: float = field(default=0.1, metadata=positive())
    h_a_m: float = field(default=0.15, metadata=positive())
    max_meas_age_s: float = field(default=0.3, metadata=positive())
    future_tolerance_s: float = field(default=0.05, metadata=positive())
    # how far below the pad's top the follower may be and still count as touching (m)
    below_tolerance_m: float = field(default=0.05, metadata=positive())
    # the estimated planar error within which a touchdown is committed (m): the pad's usable
    # radius (0.15 m) less the estimate's own error (a few cm at 2–3 m/s)
    touchdown_radius_m: float = field(default=0.12, metadata=positive())

    def __post_init__(self) -> None:
        if self.delta_m >= 2.0 * self.r_m_m:
            raise ValueError(f"delta_m ({self.delta_m}) must be below 2·r_m_m "
                             f"({2 * self.r_m_m}) so that r_in = r_m − Δ/2 stays positive")
        if self.touchdown_radius_m > self.r_m_m:
            raise ValueError(f"touchdown_radius_m ({self.touchdown_radius_m}) must be at most "
                             f"r_m_m ({self.r_m_m}): a touchdown is committed only over the pad")

    @property
    def r_in_m(self) -> float:
        return self.r_m_m - 0.5 * self.delta_m

    @property
    def r_out_m(self) -> float:
        return self.r_m_m + 0.5 * self.delta_m


def next_mode(q: int, e_p: np.ndarray, cfg: LogicConfig, fresh: bool = True,
              approach_allowed: bool = True) -> int:
    """The logic state after seeing tracking error ``e_p = x_f − x_t`` (eq. 4) in mode ``q``;
    ``fresh``: the carrier estimate rests on a measurement no older than ``max_meas_age_s``;
    ``approach_allowed``: the operator (or the dry run) lets the follower leave
    synchronization — until then it tracks the carrier at the synchronization height."""
    rho = math.hypot(float(e_p[0]), float(e_p[1]))
    if q == SYNC:
        above = float(e_p[2]) >= cfg.h_a_m
        return APPROACH if approach_allowed and above and rho <= cfg.r_in_m else SYNC
    if q == APPROACH:
        ez = float(e_p[2])
        if rho >= cfg.r_out_m or ez < -cfg.below_tolerance_m:
            return SYNC
        if fresh and ez < cfg.h_a_m and rho <= cfg.touchdown_radius_m:
            return LANDED
        return APPROACH
    if q == LANDED:
        return LANDED
    raise ValueError(f"unknown logic state q={q!r}, expected 0, 1 or 2")
