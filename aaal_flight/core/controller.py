"""The controller: one step from follower state and carrier estimate to attitude + thrust.

Pure and deterministic: no clock, no I/O; the time is the follower state's ``t_s``. The same
object flies, dry-runs and sweeps. Per step (docs/control.md):

1. carrier estimate at now (estimator chosen by config; measurements fed by :meth:`measure`);
2. e_p = x_f − x_t (eq. 4; x_f predicted across the follower state's lag, ``state_lag_s``),
   logic state q (eqs. 10–12), γ_q(e_p) and its Jacobian;
3. u_v = v_t − γ_q(e_p), e_v = v_f − u_v (eq. 6);
4. the compensator advances over the last interval and gives â_d (PO eqs. 16–19, SHC 29–30,
   AHC 31–32);
5. u_a = g e3 − D_ep γ_q (e_v − γ_q) − γ_v(e_v) − â_d [+ â_t] (eq. 18, sign of γ_v corrected;
   the estimated carrier acceleration â_t is fed forward when the estimator provides it);
6. tilt/thrust limiting (feedback scaled first) and the attitude planner.
"""

from __future__ import annotations

import math

import numpy as np

from aaal_flight.core.attitude_planner import G_M_S2, limit_acceleration, plan_attitude
from aaal_flight.core.config import ControllerConfig
from aaal_flight.core.hybrid_logic import APPROACH, LANDED, SYNC, next_mode
from aaal_flight.core.lead import PhaseLead
from aaal_flight.core.position_layer import gamma_q
from aaal_flight.core.types import (
    AttitudeThrustCommand,
    Compensator,
    ControllerRecord,
    FollowerState,
    TargetEstimate,
    TargetEstimator,
    TargetMeasurement,
)
from aaal_flight.core.velocity_layer import VelocityLayer
from aaal_flight.core.visibility import (
    orbit_centre,
    view_scale,
    watch_reference,
    wide_axis_yaw,
)
from mocap.base.frames import yaw_of

_E3G = np.array([0.0, 0.0, G_M_S2])
MAX_STEP_S = 0.1  # longest interval the compensators integrate in one step


class Controller:
    """The control core. Feed measurements with :meth:`measure`, call :meth:`step` each tick.

    The caller builds the parts and hands them in (``aaal_flight.loop.build.make_controller``
    from a config): the velocity layer, the carrier estimator and the compensator working on
    that same velocity layer.
    """

    def __init__(self, cfg: ControllerConfig, *, velocity: VelocityLayer,
                 estimator: TargetEstimator, compensator: Compensator) -> None:
        self.cfg = cfg
        self.velocity = velocity
        self.estimator = estimator
        self.compensator = compensator
        self._ff_accel = cfg.estimator.feeds_forward_accel
        self.q = SYNC
        self.touchdown_deferred = False  # this step kept q = 1 for the touchdown check
        self._t_last_meas = -math.inf
        self.rejected_measurements = 0
        self._u_wanted: np.ndarray | None = None
        self._freeze_next = False
        self._override_since: float | None = None
        self._reset_done = False
        self._t_prev: float | None = None
        self._e_v_prev = np.zeros(3)
        self._excess_prev = np.zeros(3)
        # the phase lead, on the compensation and on the feedback apart (the limiter keeps
        # them apart): one filter state each
        vel = cfg.velocity
        self._lead_ff = PhaseLead(vel.lead_s, vel.lead_lag_s)
        self._lead_fb = PhaseLead(vel.lead_s, vel.lead_lag_s)
        self._yaw: float | None = cfg.yaw_enu_rad if cfg.yaw_mode == "fixed" else None
        # camera-aware acquisition (visibility.py, docs/control.md §9)
        self._watching = cfg.acquisition.enabled
        # the watch phase's clock starts at the first step that flies with a carrier estimate,
        # not at the first measurement: in flight the camera sees the pad while PX4 still
        # hovers in its own mode before OFFBOARD (the dry run: 5-10 s), and a clock started
        # there had run out before the controller flew a single watch step (docs/control.md §9)
        self._t_watch_start: float | None = None
        self._t_yaw = 0.0

    def gamma_v(self, e_v: np.ndarray) -> np.ndarray:
        """γ_v(e_v) = σ_M(K_v e_v), saturated per axis (eq. 18)."""
        return self.velocity.gamma_v(e_v)

    def measure(self, meas: TargetMeasurement, t_now_s: float | None = None) -> bool:
        """A carrier measurement (taken at ``meas.t_meas_s``) for the estimator; ``False`` (and
        counted in :attr:`rejected_measurements`) when refused.

        Refused: a non-finite time or position (one NaN would poison every estimator for good),
        and — when ``t_now_s`` is given — a capture time in the future beyond
        ``logic.future_tolerance_s`` (one would make every later, correct measurement look out
        of order, and keep a stale estimate looking fresh).
        """
        t = meas.t_meas_s
        if not (math.isfinite(t) and np.all(np.isfinite(meas.p_enu_m))
                and (meas.v_enu_m_s is None or np.all(np.isfinite(meas.v_enu_m_s)))):
            self.rejected_measurements += 1
            return False
        if t_now_s is not None and t > t_now_s + self.cfg.logic.future_tolerance_s:
            self.rejected_measurements += 1
            return False
        self.estimator.update(meas)
        self._t_last_meas = max(self._t_last_meas, meas.t_meas_s)
        return True

    def step(self, follower: FollowerState, approach_allowed: bool = True,
             touchdown_allowed: bool = True) -> tuple[AttitudeThrustCommand, ControllerRecord]:
        """One step at ``follower.t_s``; with ``approach_allowed`` false the logic stays in
        synchronization (q = 0) and the follower tracks the carrier without descending. With
        ``touchdown_allowed`` false (the supervisor's check before the blind touchdown,
        ``safety.floor.touchdown_blocked``) a 1 → 2 transition is deferred: the logic keeps
        q = 1 and stops descending (``touchdown_deferred``) until the check passes."""
        t = follower.t_s
        cfg = self.cfg
        if self._yaw is None:
            self._yaw = yaw_of(follower.q_wxyz)
        target = self.estimator.estimate(t)
        if target is None:
            # No carrier seen yet: hold level at hover thrust; the supervisor decides the rest.
            return self._hover(t), self._record_without_target(t)

        # eq. (4) with the follower's position predicted across its estimate's lag
        e_p = follower.p_enu_m + cfg.state_lag_s * follower.v_enu_m_s - target.p_enu_m
        if self._watching:
            if self._t_watch_start is None:
                # from the capture time of the newest frame (the simulator's first step sees
                # exactly one, and its figures stay those of the clock at the first frame)
                self._t_watch_start = min(t, self._t_last_meas)
            if self._watch_over(t):
                self._watching = False
            else:
                return self._watch_step(follower, target, e_p)
        age = t - self._t_last_meas
        fresh = -cfg.logic.future_tolerance_s <= age <= cfg.logic.max_meas_age_s
        q_next = next_mode(self.q, e_p, cfg.logic, fresh, approach_allowed)
        self.touchdown_deferred = (q_next == LANDED and self.q == APPROACH
                                   and not touchdown_allowed)
        self.q = APPROACH if self.touchdown_deferred else q_next
        gam, d_gam = gamma_q(self.q, e_p, cfg.position, cfg.logic.r_in_m, cfg.logic.h_a_m)
        if (not fresh or self.touchdown_deferred) and self.q == APPROACH:
            # Dead reckoning: keep tracking the estimate in the plane, but stop descending onto
            # a pad nobody has seen lately; and likewise while the touchdown is deferred.
            gam[2] = 0.0
            d_gam[2, :] = 0.0
        u_v = target.v_enu_m_s - gam
        e_v = follower.v_enu_m_s - u_v

        dt_lead = 0.0 if self._t_prev is None else min(t - self._t_prev, MAX_STEP_S)
        if self._t_prev is not None:
            # A stalled loop must not hand the compensators one huge explicit step (PO's
            # observer is unstable per step beyond 2/L): integrate at most max_step_s of it.
            dt = min(t - self._t_prev, MAX_STEP_S)
            if dt > 0.0 and not self._freeze_next:
                self.compensator.advance(dt, self._e_v_prev, self._excess_prev)
            self._freeze_next = False
        self._t_prev = t
        a_d_hat = self.compensator.estimate(e_v)

        u_ff = _E3G - a_d_hat
        if self._ff_accel:
            u_ff = u_ff + target.a_enu_m_s2
        u_fb = -(d_gam @ (e_v - gam)) - self.gamma_v(e_v)
        u_ff = self._lead_ff.apply(dt_lead, u_ff)
        u_fb = self._lead_fb.apply(dt_lead, u_fb)
        u_wanted = u_ff + u_fb
        u_a = limit_acceleration(u_ff, u_fb, cfg.vehicle)
        if self.q == SYNC and cfg.acquisition.enabled and cfg.acquisition.view_limit_in_sync:
            # keep the pad in view: scale what the feedback adds to the feed-forward, the
            # vertical feedback too — a descent lowers the thrust, and the same horizontal
            # acceleration then needs more tilt (at the hand-over from the watch phase the
            # descent to h_sync cut u_z to g/3 and tilted a 1.8 m/s² feed-forward to 30°, the
            # pad out of view even at s = 0, so the limit gave up: docs/control.md §9)
            keep = np.array([u_ff[0], u_ff[1], max(u_ff[2], u_a[2])])  # a climb only helps
            s = self._view_scale(keep, u_a - keep, follower, target, scale_vertical=True)
            u_a = keep + s * (u_a - keep)
        self._e_v_prev = e_v
        self._excess_prev = u_a - u_wanted
        self._u_wanted = u_wanted

        if cfg.acquisition.enabled and cfg.acquisition.yaw_align:
            # turn the image's wide axis into the tilt: the pad stays in view at larger tilts
            self._yaw = wide_axis_yaw(self._yaw, u_a, t - self._t_yaw, cfg.acquisition)
        self._t_yaw = t
        q_wxyz, thrust_n, thrust_norm = plan_attitude(u_a, self._yaw, cfg.vehicle)
        cmd = AttitudeThrustCommand(t_s=t, q_wxyz=q_wxyz, thrust_norm=thrust_norm,
                                    thrust_n=thrust_n, landed=self.q == LANDED)
        rec = ControllerRecord(t_s=t, q=self.q, e_p=e_p, e_v=e_v, u_v=u_v, u_a=u_a,
                               u_a_wanted=u_wanted, a_d_hat=np.array(a_d_hat, dtype=float),
                               gamma_q=gam, target=target,
                               compensator=self.compensator.state(),
                               meas_age_s=t - self._t_last_meas)
        return cmd, rec

    def _watch_over(self, t: float) -> bool:
        acq = self.cfg.acquisition
        if self._t_watch_start is None:
            return False
        age = t - self._t_watch_start
        return age >= acq.watch_max_s or (
            age >= acq.watch_min_s and (not acq.require_converged or self.estimator.converged))

    def _view_scale(self, keep: np.ndarray, scaled: np.ndarray, follower: FollowerState,
                    target: TargetEstimate, scale_vertical: bool = False) -> float:
        acq = self.cfg.acquisition
        # where the pad will be when the attitude has followed the command (about τ later)
        lead = acq.view_lead_s
        r = (target.p_enu_m + lead * target.v_enu_m_s) - (follower.p_enu_m
                                                          + lead * follower.v_enu_m_s)
        return view_scale(keep, scaled, r, self._yaw or 0.0, self.cfg.vehicle, acq.camera,
                          acq.view_margin_px, scale_vertical=scale_vertical)

    def _watch_step(self, follower: FollowerState, target: TargetEstimate, e_p: np.ndarray
                    ) -> tuple[AttitudeThrustCommand, ControllerRecord]:
        """Watch phase (q = 0): climb, follow slowly, keep the pad in view; no compensation."""
        cfg, acq, t = self.cfg, self.cfg.acquisition, follower.t_s
        p_aim, v_aim = target.p_enu_m, target.v_enu_m_s
        if acq.aim == "orbit_centre":
            w = float(getattr(self.estimator, "omega_rad_s", 0.0))
            if w >= acq.omega_min_rad_s:
                p_aim, v_aim = orbit_centre(target.p_enu_m, target.a_enu_m_s2, w), np.zeros(3)
        u_v, du = watch_reference(follower.p_enu_m, follower.v_enu_m_s, target.p_enu_m,
                                  target.v_enu_m_s, p_aim, v_aim, acq, cfg.position.k_z_per_s)
        e_v = follower.v_enu_m_s - u_v
        u_fb = du - self.gamma_v(e_v)
        u_wanted = _E3G + u_fb
        u_a = limit_acceleration(_E3G, u_fb, cfg.vehicle)
        keep = np.array([0.0, 0.0, u_a[2]])
        u_a = keep + self._view_scale(keep, u_a - keep, follower, target) * (u_a - keep)
        # the compensator is not advanced: it starts fresh at the hand-over
        self._t_prev = t
        q_wxyz, thrust_n, thrust_norm = plan_attitude(u_a, self._yaw or 0.0, cfg.vehicle)
        cmd = AttitudeThrustCommand(t_s=t, q_wxyz=q_wxyz, thrust_norm=thrust_norm,
                                    thrust_n=thrust_n, landed=False)
        rec = ControllerRecord(t_s=t, q=self.q, e_p=e_p, e_v=e_v, u_v=u_v, u_a=u_a,
                               u_a_wanted=u_wanted, a_d_hat=np.zeros(3),
                               gamma_q=target.v_enu_m_s - u_v, target=target,
                               compensator=self.compensator.state(),
                               meas_age_s=t - self._t_last_meas)
        return cmd, rec

    def applied(self, q_wxyz: np.ndarray, thrust_norm: float, overridden: bool = False) -> None:
        """What was really sent this step, when someone else shaped it (the supervisor).

        ``overridden``: the command was replaced (a hold, a land): the compensators are frozen
        over the next interval — the follower's velocity error is then the supervisor's doing,
        and PO's adaptation (17) would integrate it (its ``e_v`` term has no notion of who
        caused it). Otherwise the supervisor's tilt/thrust shaping of the controller's own
        command enters the compensators as saturation excess (anti-windup), like the
        attitude planner's own limiting.
        """
        if self._u_wanted is None:
            return
        if overridden:
            self._freeze_next = True
            t = self._t_prev if self._t_prev is not None else 0.0
            if self._override_since is None:
                self._override_since = t
            elif not self._reset_done and t - self._override_since > self.cfg.override_reset_s:
                # a long hold: what the compensator learnt no longer applies (the follower was
                # braked, the carrier moved on); a stale â_d would keep the command pointing
                # where the hold stopped it (found in the PO dry run: a wound-up â_d kept a
                # fence hold from ever releasing)
                self.compensator.reset()
                self._reset_done = True
            return
        self._override_since = None
        self._reset_done = False
        vm = self.cfg.vehicle
        a = thrust_norm / vm.hover_thrust_norm * G_M_S2  # the linear hover-thrust model
        w, x, y, z = (float(c) for c in q_wxyz)
        b3 = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        if np.all(np.isfinite(b3)) and math.isfinite(a):
            self._excess_prev = a * b3 - self._u_wanted

    def _hover(self, t: float) -> AttitudeThrustCommand:
        vm = self.cfg.vehicle
        q_wxyz, thrust_n, thrust_norm = plan_attitude(_E3G, self._yaw or 0.0, vm)
        return AttitudeThrustCommand(t_s=t, q_wxyz=q_wxyz, thrust_norm=thrust_norm,
                                     thrust_n=thrust_n, landed=False)

    def _record_without_target(self, t: float) -> ControllerRecord:
        z = np.zeros(3)
        nan = np.full(3, np.nan)
        return ControllerRecord(t_s=t, q=self.q, e_p=nan, e_v=nan, u_v=nan, u_a=_E3G.copy(),
                                u_a_wanted=_E3G.copy(), a_d_hat=z, gamma_q=nan,
                                target=TargetEstimate(t, nan, nan, z),
                                compensator=self.compensator.state())
