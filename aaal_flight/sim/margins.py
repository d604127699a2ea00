"""Stability margins of the follower's velocity loop, measured on the simulated PX4 plant.

The loop is broken at the plant input u_a (seed eq. 18), where the controller's acceleration
command enters the attitude planner, and measured in closed loop (docs/control.md §10): the
follower hovers in synchronization (q = 0) over a pad at rest, ideal sensing, and a small
sinusoid ``d`` is added to the x component of u_a. With ``c`` the controller's own u_a_x and
``u = c + d`` what the plant receives, the loop transfer at that frequency is
``L(jω) = −C/U`` (first harmonics). Everything between u_a and the follower's velocity is in
it: PX4's attitude and rate loops, motors, rigid body, setpoint delay, EKF lag, the 100 Hz
controller; and everything of the controller: γ_v, the compensator, the position layer.

The compensators are linear at small amplitude except AHC's frequency adaptation, which would
chase the injected sinusoid: it is frozen (``k_c_per_s2 = 0``) at the operating point's ω, as
SHC's internal model is set to it. The phase margin is read at every gain crossover (the lowest
counts) and the delay margin is PM/ω_c.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from aaal_flight.core.attitude_planner import plan_attitude
from aaal_flight.core.types import FollowerState, TargetMeasurement
from aaal_flight.loop.build import make_controller
from aaal_flight.sim.scenario import ScenarioConfig
from sim_stub.estimate import StateEstimate
from sim_stub.quadrotor import Quadrotor, QuadrotorState


def operating_point(scn: ScenarioConfig, compensator: str, omega_rad_s: float
                    ) -> ScenarioConfig:
    """``scn`` with ``compensator``, ideal sensing, SHC's model and AHC's (frozen) ω at
    ``omega_rad_s``."""
    ctl = scn.controller
    comp = dataclasses.replace(
        ctl.compensator, kind=compensator,
        shc=dataclasses.replace(ctl.compensator.shc, omegas_rad_s=(omega_rad_s,)),
        ahc=dataclasses.replace(ctl.compensator.ahc, k_c_per_s2=0.0,
                                omega_init_rad_s=omega_rad_s))
    est = dataclasses.replace(ctl.estimator, kind="ideal")
    return dataclasses.replace(scn, controller=dataclasses.replace(
        ctl, compensator=comp, estimator=est))


def loop_at(scn: ScenarioConfig, w_rad_s: float, amp_m_s2: float = 0.3, axis: int = 0
            ) -> complex:
    """L(jω) at ``w_rad_s`` broken at u_a's component ``axis`` (0 east, 2 up), in closed loop
    on ``scn``'s follower."""
    cfg = scn.controller
    prm = scn.follower
    h0 = cfg.position.h_sync_m
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([0.0, 0.0, h0])))
    # the lag without the noise: the noise is no part of the loop's transfer
    est = StateEstimate(dataclasses.replace(prm.link, ekf_noise_p_m=0.0, ekf_noise_v_m_s=0.0),
                        np.random.default_rng(0))
    est.push(0.0, quad.state.p_enu_m, quad.state.v_enu_m_s, quad.state.q_wxyz)
    ctl = make_controller(cfg)
    dt = 1.0 / scn.physics_hz
    period = 1.0 / cfg.rate_hz
    w_period = 2.0 * math.pi / w_rad_s
    settle = max(3.0, 1.5 * w_period)
    n_per = max(2, math.ceil(3.0 / w_period))
    t_end = settle + n_per * w_period
    pad = TargetMeasurement(0.0, np.zeros(3), np.zeros(3))
    acc_c = acc_u = 0j
    k = 0
    k_ctrl = 0
    q_cmd = np.array([1.0, 0.0, 0.0, 0.0])
    thrust = prm.hover_thrust_norm
    while True:
        t = k * dt
        if t > t_end:
            break
        if t + 1e-9 >= k_ctrl * period:
            k_ctrl += 1
            ctl.measure(dataclasses.replace(pad, t_meas_s=t))
            fs = FollowerState(t, *est.read(t))
            _, rec = ctl.step(fs, approach_allowed=False)
            d = amp_m_s2 * math.sin(w_rad_s * t)
            c = float(rec.u_a[axis])
            u = rec.u_a.copy()
            u[axis] += d
            q_cmd, _, thrust = plan_attitude(u, 0.0, cfg.vehicle)
            if t >= settle:
                ph = complex(math.cos(w_rad_s * t), -math.sin(w_rad_s * t))
                acc_c += c * ph
                acc_u += (c + d) * ph
        st = quad.step(dt, q_cmd, thrust)
        k += 1
        est.push(k * dt, st.p_enu_m, st.v_enu_m_s, st.q_wxyz)
    return -acc_c / acc_u


@dataclass(frozen=True)
class Margins:
    crossover_rad_s: float | None
    phase_margin_deg: float | None
    delay_margin_s: float | None
    freqs_rad_s: tuple[float, ...]
    loop: tuple[complex, ...]

    def to_json(self) -> dict[str, object]:
        return {"crossover_rad_s": self.crossover_rad_s,
                "phase_margin_deg": self.phase_margin_deg,
                "delay_margin_s": self.delay_margin_s,
                "bode": [{"w_rad_s": w, "mag_db": 20 * math.log10(abs(v)),
                          "phase_deg": math.degrees(math.atan2(v.imag, v.real))}
                         for w, v in zip(self.freqs_rad_s, self.loop, strict=True)]}


def margins(freqs: list[float], loop: list[complex]) -> Margins:
    """Lowest phase margin over the gain crossovers (|L| falls through 1), and its delay margin."""
    mags = [abs(v) for v in loop]
    phases = np.unwrap([math.atan2(v.imag, v.real) for v in loop])
    best: tuple[float, float, float] | None = None
    for i in range(len(freqs) - 1):
        if mags[i] >= 1.0 > mags[i + 1]:
            f = math.log(mags[i]) / (math.log(mags[i]) - math.log(mags[i + 1]))
            wc = math.exp(math.log(freqs[i]) + f * (math.log(freqs[i + 1]) - math.log(freqs[i])))
            ph = phases[i] + f * (phases[i + 1] - phases[i])
            pm = math.degrees(ph) % 360.0 - 180.0  # distance from −180° (mod 360)
            dm = math.radians(pm) / wc if pm > 0 else 0.0
            if best is None or pm < best[1]:
                best = (wc, pm, dm)
    if best is None:
        return Margins(None, None, None, tuple(freqs), tuple(loop))
    return Margins(best[0], best[1], best[2], tuple(freqs), tuple(loop))


def measure_margins(scn: ScenarioConfig, compensator: str, omega_rad_s: float,
                    freqs: list[float] | None = None, axis: int = 0) -> Margins:
    op = operating_point(scn, compensator, omega_rad_s)
    fs = freqs or list(np.geomspace(0.4, 12.0, 16))
    return margins(fs, [loop_at(op, w, axis=axis) for w in fs])
