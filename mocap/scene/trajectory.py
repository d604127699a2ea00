"""Carrier trajectories: the landing pad's exact position, velocity and acceleration (world ENU).

The carrier is kinematic: its motion is prescribed, not simulated, so the disturbance
``a_d = a_e − v̇_t`` of seed eq. (15) is known exactly to the benchmark (and unknown to the
controller). The point described is the centre of the pad's top surface, where the ArUco marker
lies; the pad keeps a constant heading ``yaw_rad``.

Periodic paths (circle, figure-eight, vertical oscillation) are a fixed curve ``c(φ)`` run at a
phase ``φ(t)`` whose rate ramps linearly from 0 to ``omega_rad_s`` over ``ramp_s`` (so the
carrier starts at rest, as in a flight), then holds: ``v = c'(φ) φ̇``,
``a = c''(φ) φ̇² + c'(φ) φ̈``. The line is a trapezoidal speed profile: accelerate, cruise, brake
to a stop at ``length_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from mocap.base.tomlconf import bounds, positive

CarrierKind = Literal["hover", "circle", "figure_eight", "line", "vertical"]


def omega_max_rad_s(radius_m: float, tilt_max_deg: float, g_m_s2: float) -> float:
    """Fastest rate at which a vehicle tilted at most ``tilt_max_deg`` flies a circle of
    ``radius_m``: ω²R = g·tan θ_max, so ω_max = √(g·tan θ_max / R)."""
    return math.sqrt(g_m_s2 * math.tan(math.radians(tilt_max_deg)) / radius_m)


@dataclass(frozen=True)
class CarrierConfig:
    """One carrier trajectory; only the fields of its ``kind`` matter."""

    kind: CarrierKind = "circle"
    # hover point, circle/figure-eight centre, line start, oscillation mid-point (pad surface)
    center_enu_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw_rad: float = field(default=0.0, metadata=bounds(-math.pi, math.pi))
    # circle, figure-eight (half-width), vertical (amplitude)
    radius_m: float = field(default=1.0, metadata=positive())
    amplitude_m: float = field(default=0.2, metadata=positive())
    # angular rate of the periodic paths after the ramp (may be 0: the carrier stands still)
    omega_rad_s: float = field(default=0.5, metadata=bounds(0.0, 20.0))
    ramp_s: float = field(default=5.0, metadata=bounds(0.0, 600.0))
    phase0_rad: float = 0.0
    # line
    heading_rad: float = 0.0  # direction of travel from east, counter-clockwise
    speed_m_s: float = field(default=1.0, metadata=positive())
    accel_m_s2: float = field(default=1.0, metadata=positive())
    brake_m_s2: float = field(default=1.0, metadata=positive())
    length_m: float = field(default=20.0, metadata=positive())


@dataclass(frozen=True)
class CarrierSample:
    """The pad at time ``t_s``: position, velocity, acceleration (world ENU) and heading."""

    t_s: float
    p_enu_m: np.ndarray
    v_enu_m_s: np.ndarray
    a_enu_m_s2: np.ndarray
    yaw_rad: float


class Carrier:
    """Evaluate the configured trajectory at any time (pure: no state, no clock)."""

    def __init__(self, cfg: CarrierConfig) -> None:
        self.cfg = cfg
        self._c = np.array(cfg.center_enu_m, dtype=float)

    def omega_at(self, t_s: float) -> float:
        """Phase rate φ̇ (rad/s) of the periodic paths at ``t_s``."""
        return self._phase(t_s)[1]

    def _phase(self, t_s: float) -> tuple[float, float, float]:
        """φ, φ̇, φ̈ with a linear ramp of φ̇ from 0 to ω over ``ramp_s``."""
        w, tr, t = self.cfg.omega_rad_s, self.cfg.ramp_s, max(0.0, t_s)
        if tr > 0.0 and t < tr:
            return self.cfg.phase0_rad + 0.5 * w * t * t / tr, w * t / tr, w / tr
        return self.cfg.phase0_rad + w * (t - 0.5 * tr), w, 0.0

    def _line(self, t_s: float) -> tuple[float, float, float]:
        """Arc length, speed and acceleration of the accelerate–cruise–brake profile."""
        cfg = self.cfg
        a1, a2, vmax, length = cfg.accel_m_s2, cfg.brake_m_s2, cfg.speed_m_s, cfg.length_m
        # peak speed: vmax, or lower when the line is too short to reach it
        vp = min(vmax, math.sqrt(2.0 * length * a1 * a2 / (a1 + a2)))
        t1 = vp / a1
        s1 = 0.5 * a1 * t1 * t1
        s3 = 0.5 * vp * vp / a2
        t2 = t1 + (length - s1 - s3) / vp
        t3 = t2 + vp / a2
        t = max(0.0, t_s)
        if t < t1:
            return 0.5 * a1 * t * t, a1 * t, a1
        if t < t2:
            return s1 + vp * (t - t1), vp, 0.0
        if t < t3:
            tb = t - t2
            return s1 + vp * (t2 - t1) + vp * tb - 0.5 * a2 * tb * tb, vp - a2 * tb, -a2
        return length, 0.0, 0.0

    def sample(self, t_s: float) -> CarrierSample:
        """The pad's exact p, v, a at ``t_s`` (before t = 0 the carrier rests at its start)."""
        cfg = self.cfg
        kind = cfg.kind
        zero = np.zeros(3)
        if kind == "hover":
            return CarrierSample(t_s, self._c.copy(), zero, zero.copy(), cfg.yaw_rad)
        if kind == "line":
            s, sd, sdd = self._line(t_s)
            u = np.array([math.cos(cfg.heading_rad), math.sin(cfg.heading_rad), 0.0])
            return CarrierSample(t_s, self._c + s * u, sd * u, sdd * u, cfg.yaw_rad)
        phi, phid, phidd = self._phase(t_s)
        sp, cp = math.sin(phi), math.cos(phi)
        if kind == "circle":
            r = cfg.radius_m
            c = np.array([r * cp, r * sp, 0.0])
            c1 = np.array([-r * sp, r * cp, 0.0])
            c2 = np.array([-r * cp, -r * sp, 0.0])
        elif kind == "figure_eight":
            # lemniscate of Gerono: x = r sin φ, y = (r/2) sin 2φ
            r = cfg.radius_m
            s2, c2_ = math.sin(2 * phi), math.cos(2 * phi)
            c = np.array([r * sp, 0.5 * r * s2, 0.0])
            c1 = np.array([r * cp, r * c2_, 0.0])
            c2 = np.array([-r * sp, -2.0 * r * s2, 0.0])
        elif kind == "vertical":
            amp = cfg.amplitude_m
            c = np.array([0.0, 0.0, amp * sp])
            c1 = np.array([0.0, 0.0, amp * cp])
            c2 = np.array([0.0, 0.0, -amp * sp])
        else:  # pragma: no cover - CarrierKind is checked at load
            raise ValueError(f"unknown carrier kind {kind!r}")
        return CarrierSample(t_s, self._c + c, c1 * phid,
                             c2 * phid * phid + c1 * phidd, cfg.yaw_rad)
