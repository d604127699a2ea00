"""The carrier's flight plan in time: ramp up, cruise, ramp down on command (pure).

:class:`mocap.scene.trajectory.Carrier` gives the commanded path with its smooth ramp of ω from
rest. A flight also has to *stop* smoothly when the operator (or the end of ``--duration-s``)
says so, from wherever the carrier is on its path; :class:`CarrierSchedule` adds that: the
phase rate falls linearly from its value at the stop to 0 over ``stop_ramp_s`` on the same
curve (``v = c'(φ) φ̇``, ``a = c''(φ) φ̇² + c'(φ) φ̈``, the relations of the trajectory module),
and a line brakes along its direction at ``brake_m_s2``. Then the plan holds its last point.

Also here: path samplers for the pre-flight checks, the straight transit from the take-off
point to the start point, and the circle's radial/along-track error of a flown path.
No clock is read: every function takes the time.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from mocap.scene.trajectory import Carrier, CarrierConfig, CarrierSample

PERIODIC_KINDS = ("circle", "figure_eight", "vertical")


def curve_at(cfg: CarrierConfig, phi_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``c(φ)``, ``c'(φ)``, ``c''(φ)`` (world ENU) of a periodic path, from the one generator.

    Evaluated as that path run at φ̇ = 1 without a ramp, starting at φ: then ``p = c``,
    ``v = c'`` and ``a = c''`` (no copy of the curve formulas here).
    """
    s = Carrier(replace(cfg, omega_rad_s=1.0, ramp_s=0.0, phase0_rad=phi_rad)).sample(0.0)
    return s.p_enu_m, s.v_enu_m_s, s.a_enu_m_s2


def phase_at(cfg: CarrierConfig, t_s: float) -> tuple[float, float, float]:
    """φ, φ̇, φ̈ of the periodic path at ``t_s`` (the generator's linear ramp of φ̇)."""
    return Carrier(cfg)._phase(t_s)  # noqa: SLF001 - one definition of the ramp, in mocap


def start_sample(cfg: CarrierConfig) -> CarrierSample:
    """Where the trajectory starts (t = 0, at rest)."""
    return Carrier(cfg).sample(0.0)


def default_duration_s(cfg: CarrierConfig) -> float:
    """A natural length of the plan: ramp plus one period (periodic), the whole line, 10 s hover."""
    if cfg.kind in PERIODIC_KINDS:
        period = 2 * math.pi / cfg.omega_rad_s if cfg.omega_rad_s > 0 else 0.0
        return cfg.ramp_s + period
    if cfg.kind == "line":
        a1, a2, vmax, length = cfg.accel_m_s2, cfg.brake_m_s2, cfg.speed_m_s, cfg.length_m
        vp = min(vmax, math.sqrt(2.0 * length * a1 * a2 / (a1 + a2)))
        cruise = (length - 0.5 * vp * vp / a1 - 0.5 * vp * vp / a2) / vp
        return vp / a1 + cruise + vp / a2
    return 10.0


class CarrierSchedule:
    """The commanded carrier state at trajectory time ``t`` (0 = start of the ω ramp).

    Call :meth:`stop` once to ramp down from that time; :meth:`stopped` tells when the plan
    has come to rest (then :meth:`sample` holds the last point).
    """

    def __init__(self, cfg: CarrierConfig, stop_ramp_s: float) -> None:
        if not stop_ramp_s >= 0.0:
            raise ValueError(f"stop_ramp_s must be >= 0, got {stop_ramp_s!r}")
        self.cfg = cfg
        self.carrier = Carrier(cfg)
        self.stop_ramp_s = stop_ramp_s
        self.t_stop_s: float | None = None
        self._stop_state: CarrierSample | None = None
        self._phi0 = self._phid0 = 0.0
        self._t_rest_s: float | None = None

    def stop(self, t_s: float) -> None:
        """Begin the ramp down at ``t_s`` (later calls do nothing)."""
        if self.t_stop_s is not None:
            return
        self.t_stop_s = t_s
        s = self.carrier.sample(t_s)
        self._stop_state = s
        kind = self.cfg.kind
        if kind in PERIODIC_KINDS:
            self._phi0, self._phid0, _ = phase_at(self.cfg, t_s)
            self._t_rest_s = t_s + (self.stop_ramp_s if self._phid0 > 0 else 0.0)
        elif kind == "line":
            speed = float(np.linalg.norm(s.v_enu_m_s))
            self._phid0 = speed
            self._t_rest_s = t_s + speed / self.cfg.brake_m_s2
        else:
            self._t_rest_s = t_s

    def stopped(self, t_s: float) -> bool:
        """True once the ramp down (if any) is over and the plan rests."""
        if self._t_rest_s is not None:
            return t_s >= self._t_rest_s
        if self.cfg.kind == "line":  # the line stops by itself at its end
            return t_s >= default_duration_s(self.cfg)
        return False

    def sample(self, t_s: float) -> CarrierSample:
        if self.t_stop_s is None or t_s <= self.t_stop_s:
            return self.carrier.sample(t_s)
        s0 = self._stop_state
        assert s0 is not None and self._t_rest_s is not None
        tau = min(t_s, self._t_rest_s) - self.t_stop_s
        zero = np.zeros(3)
        kind = self.cfg.kind
        if kind in PERIODIC_KINDS and self._phid0 > 0:
            tr = self.stop_ramp_s
            w0 = self._phid0
            if tr > 0:
                phi = self._phi0 + w0 * tau - 0.5 * w0 * tau * tau / tr
                phid, phidd = w0 * (1.0 - tau / tr), -w0 / tr
            else:
                phi, phid, phidd = self._phi0, 0.0, 0.0
            if t_s >= self._t_rest_s:
                phid = phidd = 0.0
            c, c1, c2 = curve_at(self.cfg, phi)
            return CarrierSample(t_s, c, c1 * phid, c2 * phid * phid + c1 * phidd, s0.yaw_rad)
        if kind == "line" and self._phid0 > 0:
            u = s0.v_enu_m_s / self._phid0
            b, v0 = self.cfg.brake_m_s2, self._phid0
            if t_s >= self._t_rest_s:
                return CarrierSample(t_s, s0.p_enu_m + u * 0.5 * v0 * v0 / b, zero, zero.copy(),
                                     s0.yaw_rad)
            return CarrierSample(t_s, s0.p_enu_m + u * (v0 * tau - 0.5 * b * tau * tau),
                                 u * (v0 - b * tau), -b * u, s0.yaw_rad)
        return CarrierSample(t_s, s0.p_enu_m.copy(), zero, zero.copy(), s0.yaw_rad)


def path_samples(cfg: CarrierConfig, duration_s: float, dt_s: float,
                 stop_ramp_s: float) -> list[CarrierSample]:
    """The whole plan sampled every ``dt_s``: ramp, cruise to ``duration_s``, ramp down."""
    sched = CarrierSchedule(cfg, stop_ramp_s)
    out = []
    n = int(math.ceil(duration_s / dt_s))
    for i in range(n + 1):
        out.append(sched.sample(min(i * dt_s, duration_s)))
    sched.stop(duration_s)
    t = duration_s
    while not sched.stopped(t):
        t += dt_s
        out.append(sched.sample(t))
    out.append(sched.sample(t + dt_s))
    return out


def transit(p0_enu_m: np.ndarray, p1_enu_m: np.ndarray, speed_m_s: float,
            t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Straight move ``p0 → p1`` with a smooth-step profile ``s = 3τ² − 2τ³`` (rest to rest).

    The mean speed is ``speed_m_s`` (peak 1.5×). Returns ``p, v, a`` at ``t_s`` from the move's
    start and whether the move is over.
    """
    p0, p1 = np.asarray(p0_enu_m, float), np.asarray(p1_enu_m, float)
    d = p1 - p0
    dist = float(np.linalg.norm(d))
    zero = np.zeros(3)
    if dist < 1e-9:
        return p1.copy(), zero, zero.copy(), True
    big_t = dist / speed_m_s
    tau = min(max(t_s / big_t, 0.0), 1.0)
    s = 3 * tau * tau - 2 * tau ** 3
    sd = (6 * tau - 6 * tau * tau) / big_t
    sdd = (6 - 12 * tau) / (big_t * big_t) if tau < 1.0 else 0.0
    return p0 + s * d, sd * d, sdd * d, tau >= 1.0


def circle_errors(cfg: CarrierConfig, t_s: np.ndarray, p_enu_m: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Radial and along-track errors (m) of flown positions against the commanded circle.

    ``t_s`` are trajectory times, ``p_enu_m`` an (N, 3) array of positions at those times.
    Radial: distance from the centre minus R (> 0 outside). Along-track: R times the phase
    of the position minus the commanded phase, wrapped to (−π, π] (> 0 ahead of the command).
    """
    if cfg.kind != "circle":
        raise ValueError(f"circle_errors needs a circle, got {cfg.kind!r}")
    p = np.asarray(p_enu_m, float)
    c = np.asarray(cfg.center_enu_m, float)
    rel = p[:, :2] - c[:2]
    radial = np.hypot(rel[:, 0], rel[:, 1]) - cfg.radius_m
    phi_flown = np.arctan2(rel[:, 1], rel[:, 0])
    phi_cmd = np.array([phase_at(cfg, float(t))[0] for t in np.asarray(t_s, float)])
    dphi = np.angle(np.exp(1j * (phi_flown - phi_cmd)))
    return radial, cfg.radius_m * dphi
