"""The loop that closes the stub world with the control core: one simulated landing.

Time is owned here and nowhere else (RotorPy-style): the physics advances at a fixed step
(``physics_hz`` ≥ 500 Hz), the sensing model is polled at every physics step and delivers its
measurements when they arrive, and the controller runs at its own rate, its command held
(zero-order hold) until the next tick. Deterministic for a given scenario and seed: every
random number comes from one ``numpy.random.Generator`` made from the seed (or passed in).

The controller sees the follower's own state as PX4's EKF2 reports it over MAVLink: late and
noisy (``follower.link``, :mod:`sim_stub.estimate`; its noise from a generator of its own, so
the other random streams do not depend on it); the carrier is known only through the sensing
model.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from aaal_flight.core.types import FollowerState, TargetMeasurement
from aaal_flight.loop.build import make_controller
from aaal_flight.loop.messages import LinkStatus, Setpoint, SourceStatus, TickInput
from aaal_flight.loop.tick import ClosedLoop
from aaal_flight.sim import success
from aaal_flight.sim.scenario import ScenarioConfig
from aaal_flight.sim.sensing import IdealSensing, MocapSensing, Sensing
from aaal_flight.sim.success import Outcome
from mocap.base.frames import tilt_rad
from safety.supervisor import Supervisor
from sim_stub.carrier import Carrier
from sim_stub.estimate import StateEstimate
from sim_stub.quadrotor import Ground, Quadrotor, QuadrotorState
from sim_stub.wind import Wind, wind_force_enu_n

_PAD_THICKNESS_M = 0.05
# Below this height above the pad (m) the pad is checked at every physics step.
_NEAR_PAD_M = 0.5


@dataclass
class Trace:
    """What the plots need, one row per controller step (world ENU)."""

    t_s: list[float] = field(default_factory=list)
    q: list[int] = field(default_factory=list)
    p_follower: list[np.ndarray] = field(default_factory=list)
    p_carrier: list[np.ndarray] = field(default_factory=list)
    e_p_true: list[np.ndarray] = field(default_factory=list)
    e_p_est: list[np.ndarray] = field(default_factory=list)
    tilt_deg: list[float] = field(default_factory=list)
    a_d_hat: list[np.ndarray] = field(default_factory=list)
    a_d_true: list[np.ndarray] = field(default_factory=list)
    n_measurements: int = 0

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items() if isinstance(v, list)}


@dataclass(frozen=True)
class SimResult:
    """One landing. ``reason`` is the outcome's message; the figures are at the end time."""

    scenario: str
    outcome: Outcome
    landing_time_s: float | None  # time of q = 2 when landed, else None
    end_time_s: float
    touchdown_error_m: float | None  # true planar error at q = 2
    touchdown_vz_m_s: float | None  # follower vertical speed relative to the pad at q = 2
    max_tilt_deg: float
    wall_time_s: float
    trace: Trace | None = None
    safety_reasons: tuple[str, ...] = ()  # supervisor triggers at a safety abort


    @property
    def landed(self) -> bool:
        return self.outcome.landed

    @property
    def real_time_factor(self) -> float:
        return self.end_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def to_json(self) -> dict[str, object]:
        return {
            "scenario": self.scenario,
            "landed": self.landed,
            "outcome": self.outcome.name.lower(),
            "reason": self.outcome.value,
            "landing_time_s": self.landing_time_s,
            "end_time_s": self.end_time_s,
            "touchdown_error_m": self.touchdown_error_m,
            "touchdown_vz_m_s": self.touchdown_vz_m_s,
            "max_tilt_deg": self.max_tilt_deg,
            "wall_time_s": self.wall_time_s,
            "real_time_factor": self.real_time_factor,
            "safety_reasons": list(self.safety_reasons),
        }


def make_sensing(scn: ScenarioConfig, rng: np.random.Generator) -> Sensing:
    s = scn.sensing
    if s.kind == "ideal":
        return IdealSensing(scn.controller.rate_hz)
    if s.kind == "mocap":
        return MocapSensing(s.rate_hz, s.latency_s, s.noise_m, rng)
    if s.kind == "camera":
        from aaal_flight.sim.camera_sensing import CameraSensing
        return CameraSensing(scn, rng)
    raise ValueError(f"unknown sensing kind {s.kind!r}, expected ideal, mocap or camera")


def sim_tick_input(follower: FollowerState, delivered: list[TargetMeasurement],
                   t_pose_s: float | None, sensing: Sensing) -> TickInput:
    """The tick's input in the simulator: the follower's state is known exactly (its telemetry
    is always fresh), the links are always up, and no operator is there."""
    return TickInput(
        t_s=follower.t_s, follower=follower, measurements=tuple(delivered),
        source=SourceStatus(t_pose_s=t_pose_s,
                            t_camera_s=getattr(sensing, "t_last_frame_s", None),
                            t_marker_s=getattr(sensing, "t_last_detection_s", None)),
        link=LinkStatus.fresh(follower.t_s, battery_frac=1.0))


def run_landing(scn: ScenarioConfig, rng: np.random.Generator | None = None,
                record: bool = False) -> SimResult:
    """Simulate one landing from the fixed start until it succeeds, fails or times out."""
    wall0 = time.perf_counter()
    rng = np.random.default_rng(scn.seed) if rng is None else rng
    carrier = Carrier(scn.carrier)
    # carrier time at the follower's start (t = 0): the end of its ramp, or its own start
    t0_carrier = scn.carrier.ramp_s if scn.start.after_ramp else 0.0
    prm = scn.follower
    origin = (carrier.sample(t0_carrier).p_enu_m if scn.start.relative_to == "pad"
              else np.array(scn.carrier.center_enu_m))
    p_start = origin + np.array(scn.start.offset_enu_m)
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, p_start, scn.start.yaw_rad))
    est = StateEstimate(prm.link, np.random.default_rng((scn.seed, 0x0E4F)))
    est.push(0.0, quad.state.p_enu_m, quad.state.v_enu_m_s, quad.state.q_wxyz)
    wind = Wind(scn.wind, rng)
    sensing = make_sensing(scn, rng)
    loop = ClosedLoop(make_controller(scn.controller),
                      Supervisor(scn.safety.supervisor) if scn.safety.enabled else None)
    delivered: list[TargetMeasurement] = []  # measurements since the last control tick
    t_pose: float | None = None  # taking time of the last measurement delivered
    safety_reasons: tuple[str, ...] = ()
    trace = Trace() if record else None

    dt = 1.0 / scn.physics_hz
    ctrl_period = 1.0 / scn.controller.rate_hz
    tilt_limit = math.radians(prm.tilt_max_deg + success.TILT_MARGIN_DEG)
    pad_r2 = scn.pad.pad_radius_m ** 2
    body_r2 = scn.pad.carrier_radius_m ** 2
    fence2 = success.GEOFENCE_M ** 2
    floor = Ground(scn.pad.floor_height_m)
    wind_on = scn.wind.gust_std_m_s > 0.0 or any(scn.wind.mean_enu_m_s)

    k = 0
    k_ctrl = 0
    max_tilt = 0.0
    sp: Setpoint | None = None
    outcome: Outcome | None = None
    t_land = err_land = vz_land = None
    t = 0.0
    cs = carrier.sample(t0_carrier)
    cz_ = float(cs.p_enu_m[2])
    n_steps = int(math.ceil(success.TIMEOUT_S / dt))
    while k <= n_steps:
        t = k * dt
        st = quad.state
        tick = t + 1e-9 >= k_ctrl * ctrl_period
        # The carrier is sampled only when something needs it: a sensor event, a control
        # tick, or the follower near the pad's altitude (contact and collision checks).
        fz_ = float(st.p_enu_m[2])
        sense = t + 1e-9 >= sensing.next_event_s
        near = fz_ - cz_ < _NEAR_PAD_M
        if sense or tick or near:
            cs = carrier.sample(t0_carrier + t)
            cz_ = float(cs.p_enu_m[2])
        if sense:
            for meas in sensing.poll(t, st, cs):
                delivered.append(meas)
                t_pose = meas.t_meas_s
                if trace is not None:
                    trace.n_measurements += 1
        if tick:
            k_ctrl += 1
            rel = st.p_enu_m - cs.p_enu_m
            if float(rel @ rel) > fence2:
                outcome = Outcome.GEOFENCE
                break
            fs = FollowerState(t, *est.read(t))
            # the closed-loop tick, as in flight (aaal_flight.loop)
            res = loop.step(sim_tick_input(fs, delivered, t_pose, sensing))
            delivered = []
            cmd, rec = res.command, res.record
            if not (math.isfinite(cmd.thrust_norm) and np.all(np.isfinite(cmd.q_wxyz))):
                outcome = Outcome.NON_FINITE
                break
            if res.setpoint is None:  # the supervisor asked to land or kill
                outcome = Outcome.SAFETY_ABORT
                safety_reasons = tuple(r.name for r in res.supervisor.triggers)
                break
            sp = res.setpoint
            if trace is not None:
                trace.t_s.append(t)
                trace.q.append(rec.q)
                trace.p_follower.append(st.p_enu_m.copy())
                trace.p_carrier.append(cs.p_enu_m.copy())
                trace.e_p_true.append(st.p_enu_m - cs.p_enu_m)
                trace.e_p_est.append(np.asarray(rec.e_p, dtype=float))
                trace.tilt_deg.append(math.degrees(tilt_rad(st.q_wxyz)))
                trace.a_d_hat.append(np.asarray(rec.a_d_hat, dtype=float))
                trace.a_d_true.append(-cs.a_enu_m_s2)
            if res.touchdown:  # q = 2: judged here, the set-down is not flown
                e = st.p_enu_m - cs.p_enu_m
                t_land = t
                err_land = math.hypot(float(e[0]), float(e[1]))
                vz_land = float(st.v_enu_m_s[2] - cs.v_enu_m_s[2])
                if err_land > success.PLANAR_ERROR_MAX_M:
                    outcome = Outcome.OFF_CENTER
                elif -vz_land > success.CLOSING_SPEED_MAX_M_S:
                    outcome = Outcome.HARD
                else:
                    outcome = Outcome.LANDED
                break
        assert sp is not None  # the controller ran at k = 0

        # the surface under the follower: the pad disc, else the floor
        over_pad = False
        if near:
            fx_, fy_, _ = st.p_enu_m.tolist()
            cx_, cy_, _ = cs.p_enu_m.tolist()
            dx, dy = fx_ - cx_, fy_ - cy_
            # from beneath the pad is not "over" it: that is a collision with the carrier
            over_pad = dx * dx + dy * dy <= pad_r2 and fz_ - cz_ >= -_PAD_THICKNESS_M
        ground = Ground(cz_, cs.v_enu_m_s) if over_pad else floor
        f_ext = (wind_force_enu_n(wind.step(dt), prm.mass_kg, prm.drag_per_s) if wind_on
                 else None)
        st = quad.step(dt, sp.q_wxyz, sp.thrust_norm, f_ext, ground)
        k += 1
        est.push(k * dt, st.p_enu_m, st.v_enu_m_s, st.q_wxyz)

        _, qx, qy, _ = st.q_wxyz.tolist()
        tilt = math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy))))
        max_tilt = max(max_tilt, tilt)
        if tilt > tilt_limit:
            outcome = Outcome.TILT
            break
        if st.on_ground:
            outcome = Outcome.PAD_BEFORE_Q2 if over_pad else Outcome.FLOOR
            break
        if near and not over_pad:
            fx_, fy_, fz_ = st.p_enu_m.tolist()
            dx, dy, dz = fx_ - cx_, fy_ - cy_, fz_ - cz_
            if dz < 0.0 and dx * dx + dy * dy <= body_r2:
                outcome = Outcome.CARRIER
                break
    if outcome is None:
        outcome = Outcome.TIMEOUT
    return SimResult(
        scenario=scn.name, outcome=outcome,
        landing_time_s=t_land if outcome.landed else None,
        end_time_s=t, touchdown_error_m=err_land, touchdown_vz_m_s=vz_land,
        max_tilt_deg=math.degrees(max_tilt), wall_time_s=time.perf_counter() - wall0,
        trace=trace, safety_reasons=safety_reasons)
