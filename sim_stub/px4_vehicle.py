"""The PX4-like vehicle: arming, modes, offboard rules, failsafe, takeoff/hold/land, landing
detection and crash reports, on top of the shared plant :class:`sim_stub.quadrotor.Quadrotor`.

Pure: no sockets, no clock. Every call takes the time ``t_s``; :meth:`Px4Vehicle.step`
advances the plant. The MAVLink edge (:mod:`sim_stub.mavlink_vehicle`) turns messages into
these calls and this state into telemetry.

PX4 rules kept (commander/navigator behaviour as documented for PX4 v1.14/1.15):

* Offboard is refused unless setpoints have streamed at > 2 Hz for the last
  ``offboard_stream_min_s`` (no gap longer than 0.5 s); in offboard, setpoints older than
  ``COM_OF_LOSS_T`` trigger the ``COM_OBL_RC_ACT`` action (no RC here, so the position/altitude/
  manual/hold choices all become Hold).
* Disarm in the air is denied unless forced (21196); a forced disarm is PX4's kill.
* Auto-disarm ``COM_DISARM_LAND`` s after landing, and ``COM_DISARM_PRFLT`` s after arming
  without a takeoff.
* Takeoff climbs to ``MIS_TAKEOFF_ALT`` above the surface at ``MPC_TKO_SPEED`` then holds;
  Land descends at ``MPC_LAND_SPEED``; Hold keeps the position it was entered at.
* Mode requirements (commander's ``mode_requirements.cpp``, multicopter): Hold needs a local and
  a global position, Takeoff a local position, RTL local + global + home, Land a local
  position, Descend and Offboard-attitude only the attitude. Arming is refused when the current
  mode cannot run ("Preflight Fail: No valid local position estimate") or is Land/RTL/Descend;
  switching to a mode that cannot run is refused; a mode that stops being able to run falls
  back Hold → RTL → Land → Descend (failsafe ``checkModeFallback`` and the action chain of
  ``framework.cpp``), and returns to the intended mode when it can run again.
* The position controller and the telemetry use EKF2's estimate (:mod:`sim_stub.px4_estimator`),
  never the plant's truth: indoors it comes from the external vision the vehicle receives.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from mocap.base.frames import quat_from_yaw, quat_to_rotmat
from sim_stub.params import ParamStore
from sim_stub.position_controller import (
    PositionController,
    PositionSetpoint,
    gains_from_params,
)
from sim_stub.px4_commander import Px4Commander
from sim_stub.px4_control import PX4_PARAM_FIELDS, gains_of_params
from sim_stub.px4_estimator import Ekf2Position, GeoOrigin
from sim_stub.px4_modes import FlightMode
from sim_stub.quadrotor import Ground, Quadrotor, QuadrotorParams, QuadrotorState

# A gap in the setpoint stream longer than this breaks it (PX4: "> 2 Hz").
STREAM_GAP_MAX_S = 0.5
# Landed/in-air detection: height above the surface that counts as airborne, and how long
# contact must last before the vehicle counts as landed (PX4's land detector takes ~1 s).
AIRBORNE_HEIGHT_M = 0.1
LANDED_CONTACT_S = 0.3


class CmdResult(enum.IntEnum):
    """MAV_RESULT."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class ObLossAction(enum.IntEnum):
    """COM_OBL_RC_ACT values."""

    POSITION = 0
    ALTITUDE = 1
    MANUAL = 2
    RETURN = 3
    LAND = 4
    HOLD = 5
    TERMINATE = 6
    DISARM = 7


@dataclass(frozen=True)
class Event:
    """Something the vehicle did on its own or refused: for logs and tests."""

    t_s: float
    kind: str  # "armed", "disarmed", "mode", "offboard_loss", "touchdown", "crash", "denied", ...
    detail: str = ""


@dataclass(frozen=True)
class AttitudeTarget:
    """An offboard attitude setpoint, converted to ours: FLU→ENU quaternion, thrust in [0, 1]."""

    q_wxyz: np.ndarray | None  # None when the message ignored the attitude (rates only)
    thrust_norm: float


@dataclass
class Battery:
    """A draining battery: capacity, a current that grows with thrust, a cell voltage curve."""

    capacity_mah: float = 5000.0
    cells: int = 4
    idle_current_a: float = 0.8
    hover_current_a: float = 12.0
    used_mah: float = 0.0
    current_a: float = 0.0

    @property
    def remaining(self) -> float:
        return max(0.0, 1.0 - self.used_mah / self.capacity_mah)

    @property
    def voltage_v(self) -> float:
        return self.cells * (3.5 + 0.7 * self.remaining)

    def drain(self, dt_s: float, thrust_frac_of_hover: float, armed: bool) -> None:
        self.current_a = (self.idle_current_a + self.hover_current_a * thrust_frac_of_hover
                          if armed else 0.1)
        self.used_mah += self.current_a * dt_s / 3.6


@dataclass(frozen=True)
class VehicleRules:
    """Stub-only settings that PX4 has no parameter for."""

    offboard_stream_min_s: float = 1.0
    crash_vz_m_s: float = 1.5  # touchdown faster than this (relative, vertical) is a crash
    crash_vxy_m_s: float = 1.5  # ... or sliding faster than this across the surface
    rtl_reach_m: float = 0.3


@dataclass
class Px4Vehicle(Px4Commander):
    """One PX4-like quadrotor. Positions world ENU, attitudes FLU→ENU scalar-first."""

    quad_params: QuadrotorParams = field(default_factory=QuadrotorParams)
    params: ParamStore = field(default_factory=ParamStore)
    rules: VehicleRules = field(default_factory=VehicleRules)
    p0_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw0_rad: float = 0.0
    # False (the default): indoors, position from external vision only; True: GPS-aided
    gps: bool = False
    gps_origin: GeoOrigin = GeoOrigin(47.397742, 8.545594, 488.0)  # PX4 SITL's home

    def __post_init__(self) -> None:
        # The controller's hover thrust must be the plant's, as PX4's estimate converges to it.
        if "MPC_THR_HOVER" in self.params:
            self.params.set("MPC_THR_HOVER", self.quad_params.hover_thrust_norm)
        # PX4's attitude/rate gains are parameters: the plant's are served (unless the store
        # was given its own), and a PARAM_SET of one reaches the controllers at the next step
        given = {n for n, _ in self.params.sets}
        for name, (attr, _, _) in PX4_PARAM_FIELDS.items():
            if name in self.params and name not in given:
                self.params.set(name, getattr(self.quad_params.px4, attr))
        self._gains_version = -1
        st = QuadrotorState.hovering(self.quad_params, np.array(self.p0_enu_m), self.yaw0_rad)
        st.thrust_n = 0.0
        st.on_ground = True
        self.quad = Quadrotor(self.quad_params, st)
        self.ctrl = PositionController(gains_from_params(self.params.get))
        self.battery = Battery()
        self.mode = FlightMode.HOLD
        self.armed = False
        self.landed = True
        self.crashed: str | None = None
        self.events: list[Event] = []
        self.nav = Ekf2Position(self.params, gps=self.gps, gps_origin=self.gps_origin)
        self.nav.step(0.0, st.p_enu_m, st.v_enu_m_s, armed=False)
        # STATUSTEXTs PX4 would send (severity, text), drained by the MAVLink edge
        self.statustexts: list[tuple[int, str]] = []
        # the mode a failsafe fallback left (PX4's user-intended mode), to return to
        self._intended: FlightMode | None = None
        self.t_s = 0.0
        self._surface = Ground(float(self.p0_enu_m[2]))
        self._contact_since: float | None = 0.0
        self._t_armed = 0.0
        self._took_off = False
        self._t_landed: float | None = 0.0
        self._hold_p: np.ndarray = np.array(self.p0_enu_m, dtype=float)
        self._hold_yaw = self.yaw0_rad
        self._takeoff_z = 0.0
        self._sp_times: list[float] = []
        self._stream_start: float | None = None
        self._last_sp: float | None = None
        self._att_sp: AttitudeTarget | None = None
        self._pos_sp: PositionSetpoint | None = None
        self._q_cmd = quat_from_yaw(self.yaw0_rad)
        self._thrust_cmd = 0.0

    # ----------------------------------------------------------------- state views
    @property
    def state(self) -> QuadrotorState:
        return self.quad.state

    @property
    def home_enu_m(self) -> np.ndarray | None:
        """PX4's home (local ENU), or None while it is not set (indoors before an origin)."""
        return None if self.nav.home is None else self.nav.home.p_enu_m.copy()

    @property
    def yaw_enu_rad(self) -> float:
        r = quat_to_rotmat(self.state.q_wxyz)
        return math.atan2(r[1, 0], r[0, 0])

    @property
    def landed_state(self) -> LandedState:
        if self.landed:
            return LandedState.ON_GROUND
        if self.mode is FlightMode.TAKEOFF:
            return LandedState.TAKEOFF
        if self.mode is FlightMode.LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def command(self) -> tuple[np.ndarray, float]:
        """The attitude (FLU→ENU) and thrust given to the plant at the last step."""
        return self._q_cmd.copy(), self._thrust_cmd

    def offboard_stream_ok(self, t_s: float) -> bool:
        """Setpoints streaming at > 2 Hz for at least the last ``offboard_stream_min_s``."""
        return (self._last_sp is not None and self._stream_start is not None
                and t_s - self._last_sp <= STREAM_GAP_MAX_S
                and t_s - self._stream_start >= self.rules.offboard_stream_min_s)

    def _event(self, t_s: float, kind: str, detail: str = "") -> None:
        self.events.append(Event(t_s, kind, detail))

    # ----------------------------------------------------------------- commands
    def arm(self, t_s: float, force: bool = False) -> tuple[CmdResult, str]:
        if self.armed:
            return CmdResult.ACCEPTED, "already armed"
        if self.crashed and not force:
            return self._deny(t_s, f"arm: vehicle crashed ({self.crashed})")
        if not self.landed and not force:
            return self._deny(t_s, "arm: not landed")
        if self.mode is FlightMode.OFFBOARD and not self.offboard_stream_ok(t_s) and not force:
            return self._deny(t_s, "arm: offboard without setpoints")
        failed = None if force else self._arming_check(t_s)
        if failed is not None:
            self._say(4, "Arming denied: Resolve system health failures first")
            self._say(3, f"Preflight Fail: {failed}")
            return self._deny(t_s, f"arm: Preflight Fail: {failed}")
        self.nav.on_arm(t_s)
        self.armed = True
        self._t_armed = t_s
        self._took_off = not self.landed
        self.ctrl.reset()
        self._event(t_s, "armed", "forced" if force else "")
        return CmdResult.ACCEPTED, ""

    def disarm(self, t_s: float, force: bool = False, reason: str = "command"
               ) -> tuple[CmdResult, str]:
        if not self.armed:
            return CmdResult.ACCEPTED, "already disarmed"
        if not self.landed and not force:
            return self._deny(t_s, "disarm: in air (not forced)")
        self.armed = False
        self._event(t_s, "disarmed", reason + (" (forced)" if force else ""))
        if self.mode in (FlightMode.TAKEOFF, FlightMode.LAND, FlightMode.RTL):
            self._enter(t_s, FlightMode.HOLD)
        return CmdResult.ACCEPTED, ""

    def set_mode(self, t_s: float, mode: FlightMode) -> tuple[CmdResult, str]:
        """DO_SET_MODE / SET_MODE."""
        if mode is FlightMode.OFFBOARD and not self.offboard_stream_ok(t_s):
            return self._deny(t_s, "offboard: no setpoint stream > 2 Hz")
        missing = self.mode_missing(t_s, mode)
        if missing is not None and mode is not FlightMode.TAKEOFF:
            self._say(3, f"Switching to {mode.name.title()} is currently not possible: {missing}")
            return self._deny(t_s, f"{mode.name}: {missing}")
        if mode is FlightMode.TAKEOFF:
            return self.takeoff(t_s)
        if mode in (FlightMode.MANUAL, FlightMode.POSCTL):
            # No RC on the stub: a manual mode would fly nothing; PX4 refuses it without RC.
            return self._deny(t_s, f"{mode.name}: no RC")
        self._enter(t_s, mode)
        return CmdResult.ACCEPTED, ""

    def takeoff(self, t_s: float) -> tuple[CmdResult, str]:
        if not self.armed:
            return self._deny(t_s, "takeoff: disarmed")
        missing = self.mode_missing(t_s, FlightMode.TAKEOFF)
        if missing is not None:
            return self._deny(t_s, f"takeoff: {missing}")
        if not self.landed:
            self._enter(t_s, FlightMode.HOLD)
            return CmdResult.ACCEPTED, "already flying: hold"
        self._takeoff_z = self._surface.height_m + self.params.get("MIS_TAKEOFF_ALT")
        self._enter(t_s, FlightMode.TAKEOFF)
        return CmdResult.ACCEPTED, ""

    def land(self, t_s: float) -> tuple[CmdResult, str]:
        missing = self.mode_missing(t_s, FlightMode.LAND)
        if missing is not None:
            # PX4 refuses Land without a position; its failsafe would Descend instead
            return self._deny(t_s, f"land: {missing}")
        self._intended = None
        self._enter(t_s, FlightMode.LAND)
        return CmdResult.ACCEPTED, ""

    def _deny(self, t_s: float, why: str) -> tuple[CmdResult, str]:
        self._event(t_s, "denied", why)
        return CmdResult.DENIED, why

    def _enter(self, t_s: float, mode: FlightMode, reason: str = "") -> None:
        if mode in (FlightMode.HOLD, FlightMode.LAND) or mode is not self.mode:
            self._hold_p = self.nav.p_enu_m.copy()
            self._hold_yaw = self.yaw_enu_rad
        if mode is not self.mode:
            self.ctrl.reset()
            self._event(t_s, "mode", mode.name + (f" ({reason})" if reason else ""))
        self.mode = mode

    # ----------------------------------------------------------------- setpoints
    def _note_setpoint(self, t_s: float) -> None:
        if self._last_sp is None or t_s - self._last_sp > STREAM_GAP_MAX_S:
            self._stream_start = t_s
        self._last_sp = t_s

    def set_attitude_target(self, t_s: float, target: AttitudeTarget) -> None:
        self._note_setpoint(t_s)
        self._att_sp = target
        self._pos_sp = None

    def set_position_target(self, t_s: float, sp: PositionSetpoint) -> None:
        self._note_setpoint(t_s)
        self._pos_sp = sp
        self._att_sp = None

    # ----------------------------------------------------------------- time
    def step(self, t_s: float, dt_s: float, surface: Ground,
             f_ext_enu_n: np.ndarray | None = None) -> None:
        """Advance to ``t_s`` (= previous + ``dt_s``) with ``surface`` under the vehicle."""
        self._surface = surface
        if self.params.version != self._gains_version:
            self._gains_version = self.params.version
            self.quad.set_px4_gains(gains_of_params(self.params, self.quad_params.px4))
        self._failsafes(t_s)
        q_sp, thrust = self._setpoint(dt_s)
        self._q_cmd, self._thrust_cmd = q_sp, thrust
        self.quad.touchdown = None  # so each new contact is reported
        st = self.quad.step(dt_s, q_sp, thrust if self.armed else 0.0, f_ext_enu_n, surface)
        self.t_s = t_s
        hover_n = self.quad_params.mass_kg * self.quad_params.g_m_s2
        self.battery.drain(dt_s, st.thrust_n / hover_n, self.armed)
        td = self.quad.touchdown
        if td is not None and not self.landed:
            self._touchdown(t_s, td.v_rel_enu_m_s)
        self._land_detect(t_s, st)
        self.nav.step(t_s, st.p_enu_m, st.v_enu_m_s, self.armed)

    def _touchdown(self, t_s: float, v_rel: np.ndarray) -> None:
        vz, vxy = float(v_rel[2]), float(math.hypot(v_rel[0], v_rel[1]))
        self._event(t_s, "touchdown", f"vz={vz:.2f} vxy={vxy:.2f} m/s")
        if -vz > self.rules.crash_vz_m_s or vxy > self.rules.crash_vxy_m_s:
            self.report_crash(t_s, f"hard touchdown vz={vz:.2f} vxy={vxy:.2f} m/s")

    def report_crash(self, t_s: float, reason: str) -> None:
        """A crash (hard or off-pad touchdown): recorded, and the motors stop."""
        if self.crashed is None:
            self.crashed = reason
            self._event(t_s, "crash", reason)
        if self.armed:
            self.disarm(t_s, force=True, reason="crash")

    def _land_detect(self, t_s: float, st: QuadrotorState) -> None:
        h = float(st.p_enu_m[2]) - self._surface.height_m
        if st.on_ground:
            if self._contact_since is None:
                self._contact_since = t_s
        else:
            self._contact_since = None
        if self.landed and h > AIRBORNE_HEIGHT_M:
            self.landed = False
            self._t_landed = None
            self._took_off = True
            self._event(t_s, "takeoff_detected")
        elif (not self.landed and self._contact_since is not None
              and t_s - self._contact_since >= LANDED_CONTACT_S):
            self.landed = True
            self._t_landed = t_s
            self._event(t_s, "landed")

    def _failsafes(self, t_s: float) -> None:
        self._mode_fallback(t_s)
        if self.mode is FlightMode.OFFBOARD and self._last_sp is not None:
            if t_s - self._last_sp > self.params.get("COM_OF_LOSS_T"):
                self._offboard_loss(t_s)
        if self.armed and self.landed:
            if self._took_off and self._t_landed is not None:
                delay = self.params.get("COM_DISARM_LAND")
                if delay >= 0 and t_s - self._t_landed >= delay:
                    self.disarm(t_s, reason="auto-disarm after landing")
            elif not self._took_off:
                delay = self.params.get("COM_DISARM_PRFLT")
                if delay >= 0 and t_s - self._t_armed >= delay:
                    self.disarm(t_s, reason="auto-disarm: no takeoff")

    def _offboard_loss(self, t_s: float) -> None:
        action = ObLossAction(int(self.params.get("COM_OBL_RC_ACT")))
        why = f"offboard setpoints lost > COM_OF_LOSS_T: {action.name}"
        self._event(t_s, "offboard_loss", why)
        if action is ObLossAction.LAND:
            self._enter(t_s, FlightMode.LAND, why)
        elif action is ObLossAction.RETURN:
            self._enter(t_s, FlightMode.RTL, why)
        elif action in (ObLossAction.TERMINATE, ObLossAction.DISARM):
            self._enter(t_s, FlightMode.HOLD, why)
            self.disarm(t_s, force=True, reason=why)
        else:  # position, altitude, manual, hold: without RC PX4 ends in Hold
            self._enter(t_s, FlightMode.HOLD, why)

    def _setpoint(self, dt_s: float) -> tuple[np.ndarray, float]:
        st = self.state
        # PX4 flies its estimate, not the truth: p, v are EKF2's (attitude is the plant's)
        p, v = self.nav.p_enu_m, self.nav.v_enu_m_s
        yaw = self.yaw_enu_rad
        idle = (quat_from_yaw(yaw), 0.0)
        if not self.armed:
            return st.q_wxyz.copy(), 0.0
        self.ctrl.gains = gains_from_params(self.params.get)
        mode = self.mode
        if mode is FlightMode.OFFBOARD:
            if self._att_sp is not None:
                q = self._att_sp.q_wxyz if self._att_sp.q_wxyz is not None else self._q_cmd
                return q, float(np.clip(self._att_sp.thrust_norm, 0.0, 1.0))
            if self._pos_sp is not None:
                return self.ctrl.update(dt_s, p, v, yaw, self._pos_sp)
            return idle
        if mode is FlightMode.TAKEOFF:
            if p[2] >= self._takeoff_z - 0.15:
                self._enter(self.t_s, FlightMode.HOLD, "takeoff altitude reached")
                self._hold_p[2] = self._takeoff_z
            else:
                vz = min(self.params.get("MPC_TKO_SPEED"),
                         max(0.3, self.ctrl.gains.pos_p_z * (self._takeoff_z - p[2])))
                sp = PositionSetpoint(p_enu_m=np.array([*self._hold_p[:2], np.nan]),
                                      v_enu_m_s=np.array([np.nan, np.nan, vz]),
                                      yaw_enu_rad=self._hold_yaw)
                return self.ctrl.update(dt_s, p, v, yaw, sp)
        if self.landed and self.mode is not FlightMode.TAKEOFF:
            return idle
        land_v = np.array([np.nan, np.nan, -self.params.get("MPC_LAND_SPEED")])
        if self.mode is FlightMode.LAND:
            sp = PositionSetpoint(p_enu_m=np.array([*self._hold_p[:2], np.nan]),
                                  v_enu_m_s=land_v, yaw_enu_rad=self._hold_yaw)
        elif self.mode is FlightMode.DESCEND:
            # no horizontal estimate: level attitude (no xy control), vertical speed only
            sp = PositionSetpoint(p_enu_m=np.full(3, np.nan), v_enu_m_s=land_v,
                                  yaw_enu_rad=self._hold_yaw)
        elif self.mode is FlightMode.RTL and self.nav.home is not None:
            h = self.nav.home.p_enu_m
            home = np.array([h[0], h[1], self._hold_p[2]])
            if math.hypot(*(p[:2] - home[:2])) < self.rules.rtl_reach_m:
                self._enter(self.t_s, FlightMode.LAND, "home reached")
            sp = PositionSetpoint(p_enu_m=home, yaw_enu_rad=self._hold_yaw)
        else:  # HOLD
            sp = PositionSetpoint(p_enu_m=self._hold_p, yaw_enu_rad=self._hold_yaw)
        return self.ctrl.update(dt_s, p, v, yaw, sp)
