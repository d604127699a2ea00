"""The follower's rotational side as PX4 flies it: attitude → rate → mixer → motors → rigid body.

World ENU, body FLU, quaternions scalar-first ``(w, x, y, z)`` body → world. One
:meth:`Px4Rotors.step` advances the attitude, the body rates and the four rotor thrusts over a
physics step (sub-stepped to at most :data:`SUBSTEP_S`, PX4's rate loop runs at 400 Hz–1 kHz):

1. PX4's attitude controller (:class:`sim_stub.px4_control.AttitudeControl`) turns the
   attitude setpoint into a body-rate setpoint;
2. PX4's rate controller (:class:`sim_stub.px4_control.RateControl`) into a normalized torque;
3. PX4's allocator (:class:`sim_stub.px4_mixer.Mixer`) into four rotor commands in [0, 1],
   keeping roll and pitch before yaw when a rotor saturates, and reporting the shortfall back
   to the rate integrators;
4. each command is mapped through PX4's inverse thrust curve (``THR_MDL_FAC``) to a motor
   signal, and the real motor turns the signal into thrust along *its* curve
   (``motor_curve_fac``; the two agree on a vehicle set up as PX4's docs ask), with a first-order
   lag ``thrust_tau_s``;
5. Euler's equations ``I ω̇ = τ − ω × Iω`` with the inertia ``inertia_kg_m2`` give the body
   rates (the ω_c of seed eq. 1 is now a state, not a command), ``q̇ = ½ q ⊗ (0, ω)`` the
   attitude; the sum of the rotor thrusts along the body z axis is the ``t`` of eq. (3).

Pure floats and deterministic; the translation and ground contact stay in
:mod:`sim_stub.quadrotor`.
"""

from __future__ import annotations

import math

from mocap.base.frames import quat_step_body_rates
from sim_stub.px4_control import AttitudeControl, Px4Gains, RateControl
from sim_stub.px4_mixer import Mixer

# PX4's rate loop runs at the gyro rate (400 Hz to 1 kHz): never step it coarser than this.
SUBSTEP_S = 0.0025


def motor_signal_of_thrust(rel_thrust: float, fac: float) -> float:
    """PX4's inverse thrust curve (FunctionMotors): the signal s with f·s² + (1−f)·s = thrust."""
    if not 0.0 < fac <= 1.0:
        return rel_thrust
    b = 1.0 - fac
    return (-b + math.sqrt(b * b + 4.0 * fac * rel_thrust)) / (2.0 * fac)


class Px4Rotors:
    """PX4 attitude + rate control, allocation, motors and rotational dynamics of one quad X."""

    def __init__(self, gains: Px4Gains, mass_kg: float, g_m_s2: float, hover_thrust_norm: float,
                 arm_length_m: float, inertia_kg_m2: tuple[float, float, float],
                 yaw_moment_per_thrust_m: float, motor_curve_fac: float, thrust_tau_s: float,
                 thrust_n: float) -> None:
        # One rotor's thrust at full signal: the vehicle hovers at hover_thrust_norm (PX4's
        # MPC_THR_HOVER is the collective command in the allocator's linear units).
        self.rotor_max_n = mass_kg * g_m_s2 / (4.0 * hover_thrust_norm)
        self.att = AttitudeControl(gains)
        self.rate = RateControl(gains)
        self.mixer = Mixer(arm_length_m, self.rotor_max_n, yaw_moment_per_thrust_m)
        self.fac_px4 = gains.thr_mdl_fac
        self.fac_real = motor_curve_fac
        self.tau_s = thrust_tau_s
        self.inertia = inertia_kg_m2
        self.km = yaw_moment_per_thrust_m
        each = max(0.0, min(thrust_n / 4.0, self.rotor_max_n))
        self.rotor_n = [each, each, each, each]
        self.rotor_cmd = [each / self.rotor_max_n] * 4  # last allocated commands, for tests
        # torque per newton of each rotor: r × e3 = (y, −x) and the reaction −spin·km
        lay = self.mixer.layout
        self._torque_arms = ([r[1] for r in lay], [-r[0] for r in lay],
                             [-r[2] * yaw_moment_per_thrust_m for r in lay])
        self._saturated = False

    def set_gains(self, gains: Px4Gains) -> None:
        """New PX4 parameters (a PARAM_SET): the controllers take them, the rate integrators
        keep their state (PX4 updates the gains in place)."""
        integral = self.rate.integral
        self.att = AttitudeControl(gains)
        self.rate = RateControl(gains)
        self.rate.integral = integral
        self.fac_px4 = gains.thr_mdl_fac

    @property
    def thrust_max_n(self) -> float:
        return 4.0 * self.rotor_max_n

    def _rotor_thrust(self, u: float) -> float:
        if self.fac_px4 == self.fac_real:  # PX4's inverse cancels the real curve
            return self.rotor_max_n * u
        s = motor_signal_of_thrust(u, self.fac_px4)
        f = self.fac_real
        return self.rotor_max_n * (f * s * s + (1.0 - f) * s)

    def step(self, dt_s: float, q: tuple[float, float, float, float],
             omega: tuple[float, float, float], q_sp: tuple[float, float, float, float],
             thrust_norm: float, landed: bool
             ) -> tuple[tuple[float, float, float, float], tuple[float, float, float], float]:
        """Advance ``dt_s``: the new attitude, body rates (FLU) and collective thrust (N)."""
        n = max(1, math.ceil(dt_s / SUBSTEP_S - 1e-9))
        h = dt_s / n
        lag = 1.0 - math.exp(-h / self.tau_s) if self.tau_s > 0.0 else 1.0
        ixx, iyy, izz = self.inertia
        thrust = max(0.0, min(1.0, thrust_norm))
        w, x, y, z = q
        p, r_, yw = omega
        rotor = self.rotor_n
        rmax = self.rotor_max_n
        linear = self.fac_px4 == self.fac_real  # PX4's inverse cancels the real curve
        cx, cy, cz = self._torque_arms
        for _ in range(n):
            rate_sp = self.att.update((w, x, y, z), q_sp)
            tq = self.rate.update((p, r_, yw), rate_sp, h, landed)
            u, got = self.mixer.allocate(tq[0], tq[1], tq[2], thrust)
            if got is not None:
                self.rate.set_saturation(tq, got)
                self._saturated = True
            elif self._saturated:
                self.rate.set_saturation(tq, tq)
                self._saturated = False
            self.rotor_cmd = u
            tx = ty = tz = 0.0
            for i in range(4):
                target = rmax * u[i] if linear else self._rotor_thrust(u[i])
                ri = rotor[i] + (target - rotor[i]) * lag
                rotor[i] = ri
                tx += cx[i] * ri
                ty += cy[i] * ri
                tz += cz[i] * ri
            # Euler's equations, body frame
            dp = (tx + (iyy - izz) * r_ * yw) / ixx
            dq = (ty + (izz - ixx) * yw * p) / iyy
            dr = (tz + (ixx - iyy) * p * r_) / izz
            p, r_, yw = p + dp * h, r_ + dq * h, yw + dr * h
            w, x, y, z = quat_step_body_rates((w, x, y, z), p, r_, yw, h)
        return (w, x, y, z), (p, r_, yw), sum(self.rotor_n)
