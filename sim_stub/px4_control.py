"""PX4's multicopter attitude and rate controllers, as PX4 implements them (docs/stub-vehicle.md).

World ENU, body FLU, quaternions scalar-first ``(w, x, y, z)`` body → world. PX4 works in
NED/FRD; the control laws below are frame-free (quaternion errors, per-axis gains equal on
roll and pitch), so they are the same in ours.

* :class:`AttitudeControl` — ``mc_att_control/AttitudeControl``: the *reduced* attitude first
  (the shortest rotation of the thrust axis onto the setpoint's, so roll and pitch are never
  traded for yaw), the yaw error then scaled by ``MC_YAW_WEIGHT`` and the yaw gain divided by
  it (``setProportionalGain``), ``ω_sp = P ∘ 2·imag(q⁻¹ q_d)``, each axis limited to
  ``MC_*RATE_MAX``. The offboard attitude setpoint carries no yaw-rate feed-forward.
* :class:`RateControl` — ``lib/rate_control``: ``τ = K(P e + I∫ − D ω̇) + FF ω_sp`` with the
  integrator frozen on the ground, not grown further in the direction the allocator reports
  saturated, its gain reduced for large errors (``1 − (e/400°/s)²``) and clamped to
  ``MC_*_INT_LIM``. The D term acts on the measured angular acceleration (low-passed, as PX4's
  ``IMU_DGYRO_CUTOFF``), the yaw torque is low-passed at ``MC_YAW_TQ_CUTOFF``.

Parameter names and defaults are PX4's (``mc_att_control_params``, ``mc_rate_control_params``);
:data:`PX4_PARAM_FIELDS` maps each to its field for the stub's PARAM protocol.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from mocap.base.tomlconf import bounds


@dataclass(frozen=True)
class Px4Gains:
    """PX4's attitude/rate controller parameters (lower-case PX4 names, PX4 defaults)."""

    mc_roll_p: float = field(default=6.5, metadata=bounds(0.0, 12.0))
    mc_pitch_p: float = field(default=6.5, metadata=bounds(0.0, 12.0))
    mc_yaw_p: float = field(default=2.8, metadata=bounds(0.0, 5.0))
    mc_yaw_weight: float = field(default=0.4, metadata=bounds(0.0, 1.0))
    mc_rollrate_max_deg_s: float = field(default=220.0, metadata=bounds(0.0, 1800.0))
    mc_pitchrate_max_deg_s: float = field(default=220.0, metadata=bounds(0.0, 1800.0))
    mc_yawrate_max_deg_s: float = field(default=200.0, metadata=bounds(0.0, 1800.0))
    mc_rollrate_p: float = field(default=0.15, metadata=bounds(0.01, 0.5))
    mc_rollrate_i: float = field(default=0.2, metadata=bounds(0.0, 10.0))
    mc_rollrate_d: float = field(default=0.003, metadata=bounds(0.0, 0.01))
    mc_rollrate_ff: float = field(default=0.0, metadata=bounds(0.0, 10.0))
    mc_rollrate_k: float = field(default=1.0, metadata=bounds(0.01, 5.0))
    mc_rr_int_lim: float = field(default=0.3, metadata=bounds(0.0, 1.0))
    mc_pitchrate_p: float = field(default=0.15, metadata=bounds(0.01, 0.6))
    mc_pitchrate_i: float = field(default=0.2, metadata=bounds(0.0, 10.0))
    mc_pitchrate_d: float = field(default=0.003, metadata=bounds(0.0, 0.01))
    mc_pitchrate_ff: float = field(default=0.0, metadata=bounds(0.0, 10.0))
    mc_pitchrate_k: float = field(default=1.0, metadata=bounds(0.01, 5.0))
    mc_pr_int_lim: float = field(default=0.3, metadata=bounds(0.0, 1.0))
    mc_yawrate_p: float = field(default=0.2, metadata=bounds(0.0, 0.6))
    mc_yawrate_i: float = field(default=0.1, metadata=bounds(0.0, 10.0))
    mc_yawrate_d: float = field(default=0.0, metadata=bounds(0.0, 0.01))
    mc_yawrate_ff: float = field(default=0.0, metadata=bounds(0.0, 10.0))
    mc_yawrate_k: float = field(default=1.0, metadata=bounds(0.01, 5.0))
    mc_yr_int_lim: float = field(default=0.3, metadata=bounds(0.0, 1.0))
    mc_yaw_tq_cutoff_hz: float = field(default=2.0, metadata=bounds(0.0, 10.0))
    imu_dgyro_cutoff_hz: float = field(default=30.0, metadata=bounds(0.0, 1000.0))
    # Thrust curve PX4 assumes (rel_thrust = f·s² + (1−f)·s) and inverts on every motor.
    thr_mdl_fac: float = field(default=0.3, metadata=bounds(0.0, 1.0))


# PX4 name → (Px4Gains field, unit, doc): the parameters the stub serves (sim_stub/params.py).
PX4_PARAM_FIELDS: dict[str, tuple[str, str, str]] = {
    "MC_ROLL_P": ("mc_roll_p", "1/s", "roll attitude P"),
    "MC_PITCH_P": ("mc_pitch_p", "1/s", "pitch attitude P"),
    "MC_YAW_P": ("mc_yaw_p", "1/s", "yaw attitude P"),
    "MC_YAW_WEIGHT": ("mc_yaw_weight", "", "yaw weight of the attitude error"),
    "MC_ROLLRATE_MAX": ("mc_rollrate_max_deg_s", "deg/s", "roll rate limit"),
    "MC_PITCHRATE_MAX": ("mc_pitchrate_max_deg_s", "deg/s", "pitch rate limit"),
    "MC_YAWRATE_MAX": ("mc_yawrate_max_deg_s", "deg/s", "yaw rate limit"),
    "MC_ROLLRATE_P": ("mc_rollrate_p", "", "roll rate P"),
    "MC_ROLLRATE_I": ("mc_rollrate_i", "", "roll rate I"),
    "MC_ROLLRATE_D": ("mc_rollrate_d", "", "roll rate D"),
    "MC_ROLLRATE_FF": ("mc_rollrate_ff", "", "roll rate feed-forward"),
    "MC_ROLLRATE_K": ("mc_rollrate_k", "", "roll rate gain"),
    "MC_RR_INT_LIM": ("mc_rr_int_lim", "", "roll rate integrator limit"),
    "MC_PITCHRATE_P": ("mc_pitchrate_p", "", "pitch rate P"),
    "MC_PITCHRATE_I": ("mc_pitchrate_i", "", "pitch rate I"),
    "MC_PITCHRATE_D": ("mc_pitchrate_d", "", "pitch rate D"),
    "MC_PITCHRATE_FF": ("mc_pitchrate_ff", "", "pitch rate feed-forward"),
    "MC_PITCHRATE_K": ("mc_pitchrate_k", "", "pitch rate gain"),
    "MC_PR_INT_LIM": ("mc_pr_int_lim", "", "pitch rate integrator limit"),
    "MC_YAWRATE_P": ("mc_yawrate_p", "", "yaw rate P"),
    "MC_YAWRATE_I": ("mc_yawrate_i", "", "yaw rate I"),
    "MC_YAWRATE_D": ("mc_yawrate_d", "", "yaw rate D"),
    "MC_YAWRATE_FF": ("mc_yawrate_ff", "", "yaw rate feed-forward"),
    "MC_YAWRATE_K": ("mc_yawrate_k", "", "yaw rate gain"),
    "MC_YR_INT_LIM": ("mc_yr_int_lim", "", "yaw rate integrator limit"),
    "MC_YAW_TQ_CUTOFF": ("mc_yaw_tq_cutoff_hz", "Hz", "yaw torque low-pass"),
    "IMU_DGYRO_CUTOFF": ("imu_dgyro_cutoff_hz", "Hz", "angular acceleration low-pass (D)"),
    "THR_MDL_FAC": ("thr_mdl_fac", "", "thrust curve: f·s² + (1−f)·s"),
}

Quat = tuple[float, float, float, float]


def gains_of_params(params, base: Px4Gains) -> Px4Gains:
    """``base`` with every parameter of :data:`PX4_PARAM_FIELDS` that ``params`` (anything
    with ``in`` and ``get(name)``, e.g. the stub's ParamStore) holds."""
    import dataclasses

    values = {attr: params.get(name) for name, (attr, _, _) in PX4_PARAM_FIELDS.items()
              if name in params}
    return dataclasses.replace(base, **values)


def qmul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def qinv(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def zaxis(q: Quat) -> tuple[float, float, float]:
    """The body z axis in the world (third column of R(q))."""
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def quat_between(v1: tuple[float, float, float], v2: tuple[float, float, float]) -> Quat:
    """Shortest rotation taking unit ``v1`` onto unit ``v2`` (matrix::Quaternion(v1, v2))."""
    cx = v1[1] * v2[2] - v1[2] * v2[1]
    cy = v1[2] * v2[0] - v1[0] * v2[2]
    cz = v1[0] * v2[1] - v1[1] * v2[0]
    d = v1[0] * v2[0] + v1[1] * v2[1] + v1[2] * v2[2]
    if cx * cx + cy * cy + cz * cz < 1e-12 and d < 0.0:  # opposite: 180° about any ⊥ axis
        ax, ay, az = (1.0, 0.0, 0.0) if abs(v1[0]) < 0.9 else (0.0, 1.0, 0.0)
        px = ay * v1[2] - az * v1[1]
        py = az * v1[0] - ax * v1[2]
        pz = ax * v1[1] - ay * v1[0]
        n = math.sqrt(px * px + py * py + pz * pz)
        return (0.0, px / n, py / n, pz / n)
    w = d + 1.0
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


class AttitudeControl:
    """Quaternion P attitude control with reduced attitude and yaw weight (PX4)."""

    def __init__(self, g: Px4Gains) -> None:
        self.yaw_w = min(1.0, max(0.0, g.mc_yaw_weight))
        yaw_p = g.mc_yaw_p / self.yaw_w if self.yaw_w > 1e-4 else g.mc_yaw_p
        self.p = (g.mc_roll_p, g.mc_pitch_p, yaw_p)
        self.limit = tuple(math.radians(v) for v in (
            g.mc_rollrate_max_deg_s, g.mc_pitchrate_max_deg_s, g.mc_yawrate_max_deg_s))

    def update(self, q: Quat, qd: Quat) -> tuple[float, float, float]:
        """Body-rate setpoint (FLU, rad/s) from attitude ``q`` and setpoint ``qd``."""
        ez = zaxis(q)
        qd_red = quat_between(ez, zaxis(qd))
        if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
            qd_red = qd
        else:
            qd_red = qmul(qd_red, q)
        # the yaw left between the reduced and the full setpoint, scaled by MC_YAW_WEIGHT
        dw, _, _, dz = qmul(qinv(qd_red), qd)
        if dw < 0.0:
            dw, dz = -dw, -dz
        cw = 1.0 if dw > 1.0 else dw
        sz = 1.0 if dz > 1.0 else (-1.0 if dz < -1.0 else dz)
        if self.yaw_w == 1.0:
            yaw_q = (cw, 0.0, 0.0, sz)
        else:
            yaw_q = (math.cos(self.yaw_w * math.acos(cw)), 0.0, 0.0,
                     math.sin(self.yaw_w * math.asin(sz)))
        qe = qmul(qinv(q), qmul(qd_red, yaw_q))
        s = 2.0 if qe[0] >= 0.0 else -2.0
        p = self.p
        lim = self.limit
        r0 = s * qe[1] * p[0]
        r1 = s * qe[2] * p[1]
        r2 = s * qe[3] * p[2]
        return (lim[0] if r0 > lim[0] else (-lim[0] if r0 < -lim[0] else r0),
                lim[1] if r1 > lim[1] else (-lim[1] if r1 < -lim[1] else r1),
                lim[2] if r2 > lim[2] else (-lim[2] if r2 < -lim[2] else r2))


# PX4 updateIntegral: the I gain falls off as 1 − (e / 400°/s)² for large rate errors.
_I_FACTOR_RATE_RAD_S = math.radians(400.0)


def _lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """First-order low-pass blend factor for one step (1: no filtering)."""
    if cutoff_hz <= 0.0:
        return 1.0
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


class RateControl:
    """PX4's rate PID with feed-forward and saturation-aware integrator (per axis)."""

    def __init__(self, g: Px4Gains) -> None:
        axes = (("rollrate", "rr"), ("pitchrate", "pr"), ("yawrate", "yr"))
        self.kp = tuple(getattr(g, f"mc_{a}_k") * getattr(g, f"mc_{a}_p") for a, _ in axes)
        self.ki = tuple(getattr(g, f"mc_{a}_k") * getattr(g, f"mc_{a}_i") for a, _ in axes)
        self.kd = tuple(getattr(g, f"mc_{a}_k") * getattr(g, f"mc_{a}_d") for a, _ in axes)
        self.kff = tuple(getattr(g, f"mc_{a}_ff") for a, _ in axes)
        self.lim = tuple(getattr(g, f"mc_{s}_int_lim") for _, s in axes)
        self.dgyro_hz = g.imu_dgyro_cutoff_hz
        self.yaw_tq_hz = g.mc_yaw_tq_cutoff_hz
        self.integral = [0.0, 0.0, 0.0]
        self.sat_pos = [False, False, False]
        self.sat_neg = [False, False, False]
        self._rate_prev: tuple[float, float, float] | None = None
        self._accel = [0.0, 0.0, 0.0]
        self._yaw_tq = 0.0
        self._dt = -1.0
        self._a_d = self._a_y = 1.0

    def set_saturation(self, demanded: tuple[float, float, float],
                       allocated: tuple[float, float, float]) -> None:
        """The allocator's report: an axis whose allocated torque fell short is saturated."""
        for i in range(3):
            short = demanded[i] - allocated[i]
            self.sat_pos[i] = short > 1e-4
            self.sat_neg[i] = short < -1e-4

    def update(self, rate: tuple[float, float, float], rate_sp: tuple[float, float, float],
               dt_s: float, landed: bool) -> tuple[float, float, float]:
        """Normalized torque (roll, pitch, yaw) for the measured body ``rate`` (FLU)."""
        if dt_s != self._dt:  # the blend factors depend on the step only
            self._dt = dt_s
            self._a_d = _lowpass_alpha(self.dgyro_hz, dt_s)
            self._a_y = _lowpass_alpha(self.yaw_tq_hz, dt_s)
        acc = self._accel
        prev = self._rate_prev
        if prev is not None:
            a_d = self._a_d
            for i in range(3):
                acc[i] += a_d * ((rate[i] - prev[i]) / dt_s - acc[i])
        self._rate_prev = rate
        out = [0.0, 0.0, 0.0]
        integ = self.integral
        e_big = _I_FACTOR_RATE_RAD_S
        for i in range(3):
            e = rate_sp[i] - rate[i]
            out[i] = (self.kp[i] * e + integ[i] - self.kd[i] * acc[i]
                      + self.kff[i] * rate_sp[i])
            if landed:
                continue
            if self.sat_pos[i] and e > 0.0:
                e = 0.0
            if self.sat_neg[i] and e < 0.0:
                e = 0.0
            f = e / e_big
            f = 1.0 - f * f
            if f > 0.0:
                v = integ[i] + f * self.ki[i] * e * dt_s
                lim = self.lim[i]
                if math.isfinite(v):
                    integ[i] = lim if v > lim else (-lim if v < -lim else v)
        self._yaw_tq += self._a_y * (out[2] - self._yaw_tq)
        return out[0], out[1], self._yaw_tq
