"""One closed-loop tick, the same for a flight and for the simulator (DESIGN.md).

Per tick: the carrier measurements delivered with it go to the estimator; the controller steps
(docs/control.md); at q = 2 its command is replaced by the touchdown's level set-down; the
operator's commands become one :class:`~safety.actions.Operator`; the supervisor shapes or
replaces the command (once engaged); and what is really sent goes back to the compensators
(:meth:`Controller.applied`, the anti-windup input). The callers keep only their I/O: the
flight app reads telemetry and sends MAVLink, the simulator steps the plant.
"""

from __future__ import annotations

import dataclasses

from aaal_flight.core.controller import Controller
from aaal_flight.core.types import TargetMeasurement
from aaal_flight.loop.messages import Setpoint, TickInput, TickOutput
from mocap.base.frames import quat_from_yaw, yaw_of
from safety import floor
from safety.actions import Action, Operator
from safety.messages import SupervisorInput
from safety.supervisor import Supervisor

# q = 2: the thrust (fraction of hover) that sets the follower down on the pad (the flight's
# ``landing.touchdown_thrust_frac``; the simulator ends a landing at q = 2 and never sends it)
TOUCHDOWN_THRUST_FRAC = 0.6

# What each operator command (ground link or terminal) asks of the supervisor. Several in one
# tick: the most severe wins (``Operator`` is ordered by severity). ``disarm`` is the one that
# depends on the vehicle (:func:`operator_of`); this is its meaning in the air.
OPERATOR_COMMANDS: dict[str, Operator] = {
    "hold": Operator.HOLD,
    "resume": Operator.RESUME,
    "start_landing": Operator.RESUME,
    "abort": Operator.LAND,
    "land": Operator.LAND,
    "disarm": Operator.LAND,
    "kill": Operator.KILL,
}


def operator_of(commands: tuple[str, ...] | list[str], *, in_air: bool = True) -> Operator:
    """The most severe of the operator's commands (unknown names ask nothing).

    ``disarm`` disarms on the ground (KILL, which on the ground is a disarm); in the air it
    lands. It used to be a KILL always: one message, with no confirmation token, cut the motors
    in the air. Only ``kill`` (two steps on the ground link) does that. Unknown ``in_air``
    counts as in the air."""
    def meaning(c: str) -> Operator:
        if c == "disarm" and not in_air:
            return Operator.KILL
        return OPERATOR_COMMANDS.get(c, Operator.NONE)
    return max((meaning(c) for c in commands), default=Operator.NONE)


class ClosedLoop:
    """The controller and the supervisor of one flight; :meth:`step` once per control tick.

    The supervisor engages at the first tick of the landing sequence and stays engaged. The
    flight app begins the sequence at offboard (``TickInput.t_landing_start_s``), which it
    enters only once the estimator has converged; the simulator has no offboard, so there the
    sequence begins at the first tick at which the estimator has converged, and the hover
    command passes unsupervised before it (PX4 holds by itself before offboard in flight).
    ``supervisor=None`` (a simulation without it) passes the controller's command always.
    """

    def __init__(self, controller: Controller, supervisor: Supervisor | None, *,
                 touchdown_thrust_frac: float = TOUCHDOWN_THRUST_FRAC) -> None:
        self.controller = controller
        self.supervisor = supervisor
        self.touchdown_thrust_frac = touchdown_thrust_frac
        self._converged_once = False
        self._t_engaged: float | None = None
        self._last_action = Action.NONE  # the supervisor's at the last tick

    def prestream(self, t_s: float, q_wxyz, thrust_norm: float):  # -> (q, thrust) as sent
        """A setpoint sent before the landing sequence (the hover pre-stream before offboard):
        through the supervisor's limits (:meth:`Supervisor.prime`), so the first supervised
        tick is rate-limited from what was really sent. Without a supervisor, as given."""
        if self.supervisor is None or self._t_engaged is not None:
            return q_wxyz, thrust_norm
        return self.supervisor.prime(t_s, q_wxyz, thrust_norm)

    def measure(self, meas: TargetMeasurement, t_now_s: float | None = None) -> bool:
        """A carrier measurement as it arrives (:meth:`Controller.measure`)."""
        return self.controller.measure(meas, t_now_s=t_now_s)

    @property
    def engaged(self) -> bool:
        return self._t_engaged is not None

    def estimator_converged(self) -> bool:
        """Converged once is enough: a short data gap inflates the covariance and would hold
        the landing for good at a steady duty cycle of gaps; gaps are the pose watchdogs'
        business."""
        self._converged_once = self._converged_once or self.controller.estimator.converged
        return self._converged_once

    def step(self, inp: TickInput) -> TickOutput:
        t = inp.t_s
        ctl = self.controller
        for meas in inp.measurements:
            ctl.measure(meas, t_now_s=t)
        # the check before the blind touchdown (q = 2: reduced thrust, pose watchdogs off):
        # only really close over the pad, else the logic keeps q = 1 (safety/floor.py)
        blocked = None
        if self.supervisor is not None:
            est = ctl.estimator.estimate(t)
            f = inp.follower
            blocked = floor.touchdown_blocked(
                self.supervisor.cfg.floor, tuple(map(float, f.p_enu_m)),
                tuple(map(float, f.v_enu_m_s)),
                None if est is None else tuple(map(float, est.p_enu_m)),
                None if est is None else tuple(map(float, est.v_enu_m_s)),
                holding=self._last_action >= Action.HOLD)
        cmd, rec = ctl.step(inp.follower, approach_allowed=inp.approach_allowed,
                            touchdown_allowed=blocked is None)
        touchdown = cmd.landed
        if touchdown:
            # q = 2: set the follower down on the pad, level, at reduced thrust — a command
            # the supervisor shapes like any other
            cmd = dataclasses.replace(
                cmd, q_wxyz=quat_from_yaw(yaw_of(inp.follower.q_wxyz)),
                thrust_norm=ctl.cfg.vehicle.hover_thrust_norm * self.touchdown_thrust_frac)
        op = operator_of(inp.operator_commands, in_air=inp.link.in_air)
        converged = self.estimator_converged()
        if self._t_engaged is None and self.supervisor is not None \
                and (inp.t_landing_start_s is not None or converged):
            self._t_engaged = t
        if self._t_engaged is None or self.supervisor is None:
            return TickOutput(setpoint=Setpoint(t, cmd.q_wxyz, cmd.thrust_norm), command=cmd,
                              record=rec, supervisor=None, operator=op, touchdown=touchdown)
        f, link = inp.follower, inp.link
        out = self.supervisor.step(SupervisorInput(
            t_s=t, p_enu_m=f.p_enu_m, v_enu_m_s=f.v_enu_m_s, q_wxyz=f.q_wxyz,
            cmd_q_wxyz=cmd.q_wxyz, cmd_thrust_norm=cmd.thrust_norm, cmd_t_s=cmd.t_s,
            # the pose the *estimator* got (a dead pump or refused measurements show here)
            t_pose_s=t - rec.meas_age_s, t_camera_s=inp.source.t_camera_s,
            t_marker_s=inp.source.t_marker_s, t_telemetry_s=link.t_telemetry_s,
            t_attitude_s=link.t_attitude_s, t_heartbeat_s=link.t_heartbeat_s,
            t_flight_mode_s=link.t_flight_mode_s, telemetry_tasks_ok=link.telemetry_tasks_ok,
            armed=link.armed, link_ok=link.connected, ground_link_ok=link.ground_link_ok,
            logic_q=rec.q,
            t_landing_start_s=(inp.t_landing_start_s if inp.t_landing_start_s is not None
                               else self._t_engaged),
            estimator_converged=converged, battery_frac=link.battery_frac,
            pose_suspect=inp.source.suspect(), operator=op,
            t_mocap_s=None if inp.own_mocap is None else inp.own_mocap[0],
            q_mocap_wxyz=None if inp.own_mocap is None else inp.own_mocap[1],
            pad_p_enu_m=rec.target.p_enu_m, pad_v_enu_m_s=rec.target.v_enu_m_s,
            touchdown_blocked=blocked if ctl.touchdown_deferred else None,
            signal_abort=inp.signal_abort))
        self._last_action = out.action
        setpoint = None
        if out.action < Action.LAND or out.source == "clear":  # a land clears the carrier first
            setpoint = Setpoint(t, out.q_wxyz, out.thrust_norm)
            # what was really sent: the controller's command shaped (anti-windup input), or
            # replaced — a hold, or the touchdown's set-down — which freezes the compensators
            ctl.applied(out.q_wxyz, out.thrust_norm,
                        overridden=touchdown or out.source != "controller")
        return TickOutput(setpoint=setpoint, command=cmd, record=rec, supervisor=out,
                          operator=op, touchdown=touchdown)
