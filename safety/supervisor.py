"""The supervisor tick: triggers from the inputs, the engine's action, the command to send.

One :meth:`Supervisor.step` per control tick (and per watchdog tick of the app's thread
watchdog, which calls it with the current time and the last command: a frozen loop then
shows as a stale command, and the fallback follows without the loop's help). Order:

1. sanitize the inputs (time, follower state, command) into floats; garbage becomes triggers;
2. evaluate the trigger conditions (time, state, fence, watchdogs, aborts) and run the
   :class:`~safety.engine.Engine` with the :func:`~safety.policy.rules`;
3. pick the command source from the action (controller, brake-and-hold, a land's clearing of
   the carrier, land, kill) and pass it through :func:`~safety.limits.shape` (tilt, thrust,
   rates), the last word;
4. return a :class:`~safety.messages.SupervisorOutput` with every decision and its reasons.

Pure: time is an argument, nothing is read from clocks or sockets.
"""

from __future__ import annotations

import math

import numpy as np

from safety import attitude, floor, geofence
from safety.actions import Action, Operator, Reason
from safety.config import SafetyConfig
from safety.engine import Engine
from safety.fallback import brake
from safety.limits import Setpoint, Shaped, shape
from safety.messages import SupervisorInput, SupervisorOutput
from safety.policy import SHAPING_ACTIONS, rules

_NAN3 = (math.nan,) * 3
_NAN4 = (math.nan,) * 4
_V_CAP_M_S = 50.0  # no arena drone flies faster; larger "velocities" are garbage


def _floats(a: object, n: int) -> tuple[float, ...]:
    """``n`` floats from an array-like, or NaNs when it has the wrong shape or type."""
    try:
        vals = a.tolist() if isinstance(a, np.ndarray) else list(a)  # type: ignore[attr-defined]
        if len(vals) == n:
            return tuple(float(v) for v in vals)
    except (TypeError, ValueError, OverflowError):
        pass
    return _NAN4 if n == 4 else _NAN3


def _float(v: object) -> float:
    try:
        return float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        return math.nan


def _ladder(age_s: float, warn_s: float, warn: Reason, abort_s: float, abort: Reason
            ) -> tuple[Reason, ...]:
    """One stream's watchdog: older than ``abort_s`` → ``abort``, else older than ``warn_s``
    → ``warn`` (coast on the estimate, or hold), else nothing."""
    if age_s > abort_s:
        return (abort,)
    if age_s > warn_s:
        return (warn,)
    return ()


def _unit_quat(q: tuple[float, ...]) -> tuple[tuple[float, float, float, float] | None, float]:
    """(unit quaternion or None when not finite / zero, norm of the raw quaternion)."""
    w, x, y, z = q
    if not math.isfinite(w + x + y + z):
        return None, math.nan
    m = max(abs(w), abs(x), abs(y), abs(z))
    if m == 0.0:
        return None, 0.0
    # Scale first so that huge or tiny entries neither overflow nor underflow.
    w, x, y, z = w / m, x / m, y / m, z / m
    ns = math.sqrt(w * w + x * x + y * y + z * z)
    norm = m * ns
    if norm < 1e-6:
        return None, norm
    return (w / ns, x / ns, y / ns, z / ns), norm


class Supervisor:
    """Stateful supervisor (engine state, previous emitted setpoint); time passed in."""

    def __init__(self, cfg: SafetyConfig) -> None:
        self.cfg = cfg
        self._engine = Engine(rules(cfg))
        lim = cfg.limits
        self._tilt_max = math.radians(lim.tilt_max_deg)
        self._coast_tilt = math.radians(lim.coast_tilt_max_deg)
        self._hold_tilt = math.radians(cfg.fallback.hold_tilt_max_deg)
        self._tilt_rate = math.radians(lim.tilt_rate_max_deg_s)
        self._yaw_rate = math.radians(lim.yaw_rate_max_deg_s)
        self._fail_tilt = math.radians(cfg.abort.attitude_failure_deg)
        self._prev: Setpoint | None = None
        self._t_prev: float | None = None  # last valid tick time
        self._misses = 0
        self._shaping_prev: tuple[Reason, ...] = ()
        self._fence_hold = False  # FENCE_PREDICTED active at the last tick
        self._floor_hold = False  # FLOOR_PREDICTED active at the last tick
        self._t_clear: float | None = None  # LAND: when clearing the carrier started
        self._clear_done = False  # LAND: clear (or given up), PX4 may land straight down

    @property
    def previous_setpoint(self) -> Setpoint | None:
        """The last emitted setpoint in limit coordinates (None before the first tick)."""
        return self._prev

    def _age(self, t: float, t_last: float | None) -> float:
        if t_last is None:
            return math.inf
        a = t - _float(t_last)
        if not math.isfinite(a) or a < -self.cfg.watchdog.future_tolerance_s:
            return math.inf  # never received, garbage or from the future: not fresh
        return max(a, 0.0)

    def _shape(self, target: Setpoint, prev: Setpoint | None, dt: float,
               tilt_max: float) -> Shaped:
        """``limits.shape`` with the configured limits (rates only apply with a ``prev``)."""
        lim = self.cfg.limits
        return shape(target, prev, dt, tilt_max_rad=tilt_max, thrust_min=lim.thrust_min_norm,
                     thrust_max=lim.thrust_max_norm, tilt_rate_rad_s=self._tilt_rate,
                     yaw_rate_rad_s=self._yaw_rate,
                     thrust_rate_per_s=lim.thrust_rate_max_per_s)

    def _accel(self, q: tuple[float, float, float, float] | None, thrust: float
               ) -> tuple[float, float, float] | None:
        """A command as an acceleration (world ENU): thrust·(R e3) − g e3 through the
        hover-thrust model; None for a garbage one."""
        if q is None or not math.isfinite(thrust):
            return None
        w, x, y, z = q
        g = 9.81
        a = thrust / self.cfg.limits.hover_thrust_norm * g
        return (a * 2.0 * (x * z + w * y), a * 2.0 * (y * z - w * x),
                a * (1.0 - 2.0 * (x * x + y * y)) - g)

    def _setpoint_accel(self) -> tuple[float, float, float]:
        """The acceleration of the last emitted setpoint, the one the vehicle is flying now
        (zero before the first)."""
        sp = self._prev
        if sp is None:
            return (0.0, 0.0, 0.0)
        a = self._accel(attitude.compose(sp.tx, sp.ty, sp.yaw), sp.thrust)
        return (0.0, 0.0, 0.0) if a is None else a

    def _command_accel(self, inp: SupervisorInput) -> tuple[float, float, float] | None:
        """The controller's command as an acceleration (None for a garbage command)."""
        q, _ = _unit_quat(_floats(inp.cmd_q_wxyz, 4))
        return self._accel(q, _float(inp.cmd_thrust_norm))

    def _release_would_breach(self, inp: SupervisorInput, px: float, py: float, pz: float,
                              vx: float, vy: float, vz: float) -> bool:
        """Would the controller's command, flown for the lookahead, end in a fence conflict?

        The command's acceleration is thrust·(R e3) − g e3 through the hover-thrust model; the
        stop point is that of the velocity after the lookahead (``geofence.predicted_point``).
        A garbage command counts as unsafe."""
        cfg = self.cfg
        acc = self._command_accel(inp)
        if acc is None:
            return True
        ax, ay, az = acc
        t = cfg.fence.lookahead_s
        p1 = (px + vx * t + 0.5 * ax * t * t, py + vy * t + 0.5 * ay * t * t,
              pz + vz * t + 0.5 * az * t * t)
        v1 = (vx + ax * t, vy + ay * t, vz + az * t)
        stop = geofence.predicted_point(cfg.fence, *p1, *v1,
                                        k_v_per_s=cfg.fallback.hold_k_v_per_s)
        return not geofence.inside_m(cfg.fence, *stop, floor=False) >= cfg.fence.margin_m

    def _tilt_corroborated(self, t: float, inp: SupervisorInput, vz: float) -> bool:
        """Is the vehicle's reported tilt beyond the failure angle backed by a second source?

        Either the follower's own mocap attitude (fresh) is beyond it too, or the position
        stream shows the fall such a tilt implies (a descent faster than
        ``attitude_failure_fall_m_s``). An 80° ATTITUDE_QUATERNION stream sent from another
        process as system 1 / component 1 killed the motors in the dry run: the attitude
        stream alone now lands instead."""
        ab = self.cfg.abort
        if vz < -ab.attitude_failure_fall_m_s:
            return True
        if inp.q_mocap_wxyz is None or self._age(t, inp.t_mocap_s) > ab.attitude_mocap_max_age_s:
            return False
        qm, _ = _unit_quat(_floats(inp.q_mocap_wxyz, 4))
        return qm is not None and attitude.tilt_of(*qm) > self._fail_tilt

    def _clearing(self, t: float, action: Action, possible: bool,
                  p: tuple[float, float, float], pad_p: tuple[float, ...] | None,
                  pad_v: tuple[float, ...] | None) -> tuple[float, float] | None:
        """LAND's first step: the velocity that clears the carrier (``floor.clear_velocity``)
        until the follower is clear, for at most ``floor.clear_max_s``, and only where it is
        ``possible`` (a finite state, not at q = 2, inside the fence); None once PX4 may land
        straight down, latched as LAND is."""
        if action is not Action.LAND or self._clear_done:
            return None
        if self._t_clear is None:
            self._t_clear = t
        v = None
        if possible and t - self._t_clear <= self.cfg.floor.clear_max_s:
            v = floor.clear_velocity(self.cfg.floor, p, pad_p, pad_v)  # type: ignore[arg-type]
        self._clear_done = v is None
        return v

    def prime(self, t_s: float, q_wxyz: object, thrust_norm: float) -> tuple[np.ndarray, float]:
        """A setpoint sent before the supervisor engages (the hover pre-stream that PX4 needs
        before offboard), through the static limits (tilt, thrust bounds; a garbage one becomes
        level at hover thrust); returns it as sent, and remembers it as the previous setpoint.

        Before, the pre-stream bypassed the supervisor and the first supervised tick had no
        previous setpoint, so no rate limit: it could jump from the hover to any command. Now
        the first tick is rate-limited from the last primed setpoint, over the time since.
        Call it only before the first :meth:`step`."""
        t = _float(t_s)
        lim = self.cfg.limits
        q, _ = _unit_quat(_floats(q_wxyz, 4))
        thrust = _float(thrust_norm)
        if q is None or not math.isfinite(thrust):
            q, thrust = (1.0, 0.0, 0.0, 0.0), lim.hover_thrust_norm
        tx, ty, yaw = attitude.decompose(*q)  # yaw 0 when undefined
        sp = self._shape(Setpoint(tx, ty, yaw, thrust), None, 0.0, self._tilt_max).setpoint
        self._prev = sp
        if math.isfinite(t):
            self._t_prev = t
        return np.array(attitude.compose(sp.tx, sp.ty, sp.yaw)), sp.thrust

    def step(self, inp: SupervisorInput) -> SupervisorOutput:
        cfg, wd = self.cfg, self.cfg.watchdog
        conds: set[Reason] = set()

        # 1. time
        t = _float(inp.t_s)
        t_prev = self._t_prev
        if math.isfinite(t) and (t_prev is None or t >= t_prev):
            dt = 0.0 if t_prev is None else t - t_prev
            self._t_prev = t
            if t_prev is not None and dt > wd.deadline_s:
                self._misses += 1
            else:
                self._misses = 0
        else:
            conds.add(Reason.TIME_INVALID)
            t = 0.0 if t_prev is None else t_prev  # decide on the last valid time
            dt = 0.0  # and change nothing: the rate limits then hold the last setpoint
        if self._misses >= wd.deadline_misses:
            conds.add(Reason.LOOP_LATE)

        # 2. follower state and fence
        px, py, pz = _floats(inp.p_enu_m, 3)
        vx, vy, vz = _floats(inp.v_enu_m_s, 3)
        qf, _ = _unit_quat(_floats(inp.q_wxyz, 4))
        state_ok = qf is not None and math.isfinite(px + py + pz + vx + vy + vz)
        a_now = self._setpoint_accel()  # flown on during the reaction, fence and floor
        fence = geofence.check(cfg.fence, px, py, pz, vx, vy, vz,
                               k_v_per_s=cfg.fallback.hold_k_v_per_s, a_enu_m_s2=a_now)
        follower_yaw = math.nan
        # At q = 2 the set-down is committed (it is meant to touch the pad, checked before it
        # started: TOUCHDOWN_BLOCKED below); the contact checks and the descent limit stop.
        touchdown = _float(inp.logic_q) == 2.0
        surface: floor.Surface | None = None
        pad_p = _floats(inp.pad_p_enu_m, 3) if inp.pad_p_enu_m is not None else None
        pad_v = _floats(inp.pad_v_enu_m_s, 3) if inp.pad_v_enu_m_s is not None else None
        if state_ok and not touchdown:
            surface = floor.surface_under(cfg.floor, (px, py, pz), (vx, vy, vz), pad_p, pad_v)
            acc = self._command_accel(inp)
            if floor.hold_needed(cfg.floor, surface, cfg.fallback.hold_k_v_per_s,
                                 az_now_m_s2=a_now[2], holding=self._floor_hold,
                                 az_cmd_m_s2=None if acc is None else acc[2]):
                conds.add(Reason.FLOOR_PREDICTED)
        if inp.touchdown_blocked is not None:
            conds.add(Reason.TOUCHDOWN_BLOCKED)
        if not state_ok:
            conds.add(Reason.STATE_INVALID)
        else:
            if fence.violation:
                conds.add(Reason.FENCE_BREACH)
            elif fence.conflict:
                conds.add(Reason.FENCE_PREDICTED)
            elif self._fence_hold and self._release_would_breach(inp, px, py, pz, vx, vy, vz):
                # Holding short of the fence: released now, the controller's command (still
                # chasing a carrier beyond the fence) would carry the follower through it, so
                # the hold stays until the command itself is safe, not only until the
                # follower is at rest.
                conds.add(Reason.FENCE_PREDICTED)
            if attitude.tilt_of(*qf) > self._fail_tilt:
                conds.add(Reason.ATTITUDE_FAILURE)  # LAND: one stream's word
                if self._tilt_corroborated(t, inp, vz):
                    conds.add(Reason.ATTITUDE_FAILURE_CONFIRMED)  # KILL: two sources agree
            follower_yaw = attitude.decompose(*qf)[2]

        # 3. watchdogs. At q = 2 the touchdown is committed: the last h_a (15 cm) are flown
        # blind on purpose (a down-looking camera loses the pad there), so the pose, camera and
        # marker watchdogs no longer abort; the app's touchdown timeout hands over to PX4 land.
        age_pose = self._age(t, inp.t_pose_s)
        age_cam = self._age(t, inp.t_camera_s)
        age_marker = self._age(t, inp.t_marker_s)
        if not touchdown:
            conds.update(_ladder(age_pose, wd.pose_coast_s, Reason.POSE_COAST,
                                 wd.pose_abort_s, Reason.POSE_LOST))
            if inp.pose_suspect is not None:
                conds.add(Reason.POSE_SUSPECT)
            if wd.camera_required:
                conds.update(_ladder(age_cam, wd.camera_coast_s, Reason.CAMERA_COAST,
                                     wd.camera_abort_s, Reason.CAMERA_LOST))
            if wd.marker_required:
                conds.update(_ladder(age_marker, wd.marker_lost_s, Reason.MARKER_LOST,
                                     wd.marker_abort_s, Reason.MARKER_LOST_ABORT))
        age_tel = self._age(t, inp.t_telemetry_s)
        if age_tel > wd.telemetry_lost_s:
            conds.add(Reason.TELEMETRY_LOST)
        age_att = self._age(t, inp.t_attitude_s)
        if age_att > wd.telemetry_lost_s:
            conds.add(Reason.ATTITUDE_LOST)
        age_hb = self._age(t, inp.t_heartbeat_s)
        if age_hb > wd.heartbeat_lost_s:
            conds.add(Reason.HEARTBEAT_LOST)
        age_mode = self._age(t, inp.t_flight_mode_s)
        if age_mode > wd.heartbeat_lost_s:
            conds.add(Reason.FLIGHT_MODE_STALE)
        if not inp.telemetry_tasks_ok:
            conds.add(Reason.TELEMETRY_TASK_DEAD)
        if not inp.link_ok:
            conds.add(Reason.LINK_LOST)
        if not inp.ground_link_ok:
            conds.update((Reason.GROUND_LINK_LOST, Reason.GROUND_LINK_LOST_LONG))
        age_cmd = self._age(t, inp.cmd_t_s)
        conds.update(_ladder(age_cmd, wd.command_stale_s, Reason.COMMAND_STALE,
                             wd.command_frozen_s, Reason.LOOP_FROZEN))

        # 4. the command itself
        cq, cnorm = _unit_quat(_floats(inp.cmd_q_wxyz, 4))
        cthrust = _float(inp.cmd_thrust_norm)
        if cq is None or not math.isfinite(cthrust):
            conds.add(Reason.COMMAND_INVALID)
        elif abs(cnorm - 1.0) > cfg.limits.quat_norm_tol:
            conds.add(Reason.COMMAND_NONUNIT)

        # 5. estimator, battery, landing logic, operator, signals
        if not inp.estimator_converged:
            conds.add(Reason.ESTIMATOR_NOT_CONVERGED)
        battery = _float(inp.battery_frac)
        if not math.isfinite(battery):
            # a NaN compares false with both thresholds: say that they cannot fire
            conds.add(Reason.BATTERY_UNKNOWN)
        elif battery < cfg.abort.battery_land_frac:
            conds.add(Reason.BATTERY_CRITICAL)
        elif battery < cfg.abort.battery_warn_frac:
            conds.add(Reason.BATTERY_LOW)
        if inp.t_landing_start_s is not None:
            if self._age(t, inp.t_landing_start_s) > cfg.abort.landing_timeout_s:
                conds.add(Reason.LANDING_TIMEOUT)
        op = inp.operator
        if op is Operator.HOLD:
            conds.add(Reason.OPERATOR_HOLD)
        elif op is Operator.LAND:
            conds.add(Reason.OPERATOR_LAND)
        elif op is Operator.KILL:
            conds.add(Reason.OPERATOR_KILL)
        if inp.signal_abort:
            conds.add(Reason.SIGNAL_ABORT)

        res = self._engine.update(t, conds, armed=bool(inp.armed),
                                  resume=op is Operator.RESUME)
        self._fence_hold = Reason.FENCE_PREDICTED in res.active
        self._floor_hold = Reason.FLOOR_PREDICTED in res.active
        action = res.action

        # 6. the command to send (a land first clears the carrier: PX4 lands straight down)
        clear = self._clearing(t, action, state_ok and not touchdown and not fence.violation,
                               (px, py, pz), pad_p, pad_v)
        prev = self._prev
        yaw = prev.yaw if prev is not None else (
            follower_yaw if math.isfinite(follower_yaw) else 0.0)
        lim = cfg.limits
        shaping: list[Reason] = []
        if action is Action.KILL:
            source = "kill"
            sp = Setpoint(0.0, 0.0, yaw, 0.0)
        else:
            tilt_max = self._tilt_max
            # An unusable command falls back to the brake whatever the policy says about it.
            if action >= Action.HOLD or cq is None or not math.isfinite(cthrust):
                source = "land" if action is Action.LAND else "hold"
                vs = math.sqrt(vx * vx + vy * vy + vz * vz) if state_ok else math.nan
                k = _V_CAP_M_S / vs if vs > _V_CAP_M_S else 1.0
                cvx, cvy = (0.0, 0.0) if clear is None else clear
                if clear is not None:  # to the clearing velocity, at the follower's height
                    source = "clear"
                    shaping.append(Reason.LAND_CLEARING)
                target = brake(vx * k - cvx, vy * k - cvy, vz * k,
                               vz_ref_m_s=(-cfg.fallback.land_descent_m_s
                                           if source == "land" else 0.0),
                               k_v_per_s=cfg.fallback.hold_k_v_per_s,
                               tilt_max_rad=self._hold_tilt,
                               hover_thrust_norm=lim.hover_thrust_norm, yaw_rad=yaw)
            else:
                source = "controller"
                if action >= Action.LIMIT and (Reason.POSE_COAST in res.active
                                               or Reason.CAMERA_COAST in res.active):
                    tilt_max = self._coast_tilt
                tx, ty, cyaw = attitude.decompose(*cq, yaw_if_undefined=yaw)
                target = Setpoint(tx, ty, cyaw, cthrust)
                if surface is not None:
                    # the descent-rate limit by height: too fast for the height, the thrust
                    # comes up to brake the excess (the controller keeps steering)
                    need = floor.descent_thrust_norm(
                        cfg.floor, surface, k_v_per_s=cfg.fallback.hold_k_v_per_s,
                        hover_thrust_norm=lim.hover_thrust_norm,
                        tilt_rad=min(math.hypot(tx, ty), tilt_max))
                    if need is not None and need > cthrust:
                        target = Setpoint(tx, ty, cyaw, need)
                        shaping.append(Reason.DESCENT_LIMITED)
            shaped = self._shape(target, prev, dt, tilt_max)
            sp = shaped.setpoint
            if source == "controller":
                if shaped.tilt_limited:
                    shaping.append(Reason.TILT_LIMITED)
                if shaped.thrust_limited:
                    shaping.append(Reason.THRUST_LIMITED)
                if shaped.rate_limited:
                    shaping.append(Reason.RATE_LIMITED)
                for r in shaping:
                    if SHAPING_ACTIONS[r] > action:
                        action = SHAPING_ACTIONS[r]
        if not math.isfinite(sp.tx + sp.ty + sp.yaw + sp.thrust):
            # Unreachable by construction (inputs are sanitized); kept so that nothing
            # non-finite can ever leave, whatever a future change does.
            sp = prev if prev is not None else Setpoint(0.0, 0.0, 0.0, lim.hover_thrust_norm)
        self._prev = sp
        shaping_now = tuple(shaping)
        new_shaping = tuple(r for r in shaping_now if r not in self._shaping_prev)
        gone_shaping = tuple(r for r in self._shaping_prev if r not in shaping_now)
        self._shaping_prev = shaping_now
        qo = attitude.compose(sp.tx, sp.ty, sp.yaw)

        measures = {
            "age_pose_s": age_pose, "age_camera_s": age_cam, "age_marker_s": age_marker,
            "age_telemetry_s": age_tel, "age_attitude_s": age_att, "age_heartbeat_s": age_hb,
            "age_flight_mode_s": age_mode, "age_command_s": age_cmd,
            "fence_inside_m": fence.inside_m, "fence_predicted_inside_m":
                fence.predicted_inside_m,
            "cmd_quat_norm": cnorm, "cmd_thrust_norm": cthrust, "dt_s": dt,
            "deadline_misses": float(self._misses), "logic_q": _float(inp.logic_q),
            "battery_frac": battery,
        }
        if surface is not None:
            measures.update({
                "surface_pad": float(surface.name == "pad"),
                "surface_height_m": surface.height_m, "closing_m_s": surface.closing_m_s,
                "pad_offset_m": surface.offset_m,
                "descent_allowed_m_s": floor.descent_allowed_m_s(cfg.floor, surface.height_m)})
        return SupervisorOutput(
            t_s=t, action=action, q_wxyz=np.array(qo), thrust_norm=sp.thrust,
            source=source, triggers=res.active + shaping_now,  # type: ignore[arg-type]
            activated=res.activated + new_shaping,  # type: ignore[arg-type]
            cleared=res.cleared + gone_shaping, measures=measures)  # type: ignore[arg-type]
