"""What a flight reports: the summary (:class:`FlightResult`), one log row per tick and one
ground-link telemetry sample per tick (keys of docs/ground-link-schema.json)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from aaal_flight.core.config import ControllerConfig
from aaal_flight.edges.vehicle_link import Telemetry
from aaal_flight.log.writer import flatten
from aaal_flight.loop.messages import LinkStatus, TickInput, TickOutput
from mocap.base.frames import tilt_rad


@dataclass
class FlightResult:
    """The summary of one flight, the same keys as ``aaal sim --json`` where they apply."""

    landed: bool = False
    landing_time_s: float | None = None
    touchdown_error_m: float | None = None
    touchdown_vz_m_s: float | None = None
    max_tilt_deg: float = 0.0
    reason: str = ""
    supervisor_actions: dict[str, int] = field(default_factory=dict)
    log_dir: str = ""
    ticks: int = 0
    loop_period_p99_ms: float | None = None
    log_failed: str | None = None  # why the flight log stopped writing, if it did
    log_lost_rows: int = 0
    # the pose source's counters at the end (frames processed/detected/skipped, detections
    # placed with a held attitude, mocap samples rejected …): the numbers behind "pose lost"
    source_counters: dict[str, int] = field(default_factory=dict)
    # the follower's own mocap pose, logged beside the flight (aaal_flight/log/own_pose.py):
    # samples logged and what the ingest checks refused; empty when there was none to read
    follower_mocap: dict[str, int] = field(default_factory=dict)
    # what the vehicle link refused: raw telemetry from other ids or that did not parse, and
    # datagrams from other senders at the peer gate (vehicle.peer)
    link_counters: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def tick_row(inp: TickInput, res: TickOutput, tel: Telemetry) -> dict[str, Any]:
    """One row of the flight log: the tick's input, the controller's internals (seed symbols)
    and the supervisor's decision."""
    f, rec, cmd, out = inp.follower, res.record, res.command, res.supervisor
    sent_q = out.q_wxyz if out is not None else cmd.q_wxyz
    row: dict[str, Any] = {"t_s": inp.t_s, "q": rec.q}
    for name, v in (("p_f", f.p_enu_m), ("v_f", f.v_enu_m_s), ("q_f", f.q_wxyz),
                    ("p_t", rec.target.p_enu_m), ("v_t", rec.target.v_enu_m_s),
                    ("a_t", rec.target.a_enu_m_s2), ("e_p", rec.e_p), ("e_v", rec.e_v),
                    ("u_v", rec.u_v), ("u_a", rec.u_a), ("u_a_wanted", rec.u_a_wanted),
                    ("a_d_hat", rec.a_d_hat), ("cmd_q", cmd.q_wxyz), ("out_q", sent_q)):
        flatten(name, v, row)
    row.update({
        "cmd_thrust": cmd.thrust_norm,
        "out_thrust": out.thrust_norm if out is not None else cmd.thrust_norm,
        "tilt_deg": math.degrees(tilt_rad(f.q_wxyz)), "action": res.action.name,
        "source": out.source if out is not None else "controller",
        "triggers": "|".join(r.name for r in out.triggers) if out is not None else "",
        "t_pose_s": inp.source.t_pose_s, "pose_suspect": inp.source.suspect() or "",
        "t_telemetry_s": tel.t_position_s,
        "flight_mode": tel.flight_mode, "armed": int(tel.armed),
    })
    return row


def telemetry_sample(res: TickOutput, tel: Telemetry, ctl: ControllerConfig,
                     converged: bool) -> dict[str, Any]:
    """One telemetry sample in the keys of docs/ground-link-schema.json."""
    rec, out = res.record, res.supervisor
    return {"q": rec.q, "e_p_m": rec.e_p, "e_v_m_s": rec.e_v,
            "target_p_enu_m": rec.target.p_enu_m, "target_v_enu_m_s": rec.target.v_enu_m_s,
            "estimator": {"kind": ctl.estimator.kind, "converged": converged},
            "compensator": {"kind": ctl.compensator.kind, "a_d_hat_m_s2": rec.a_d_hat},
            "px4_mode": tel.flight_mode, "armed": tel.armed,
            "battery_pct": tel.battery_frac * 100.0,
            "supervisor_action": res.action.name,
            "supervisor_reason": "; ".join(r.message for r in out.triggers) if out else "",
            "p_enu_m": tel.p_enu_m}


def link_status(tel: Telemetry, tasks_alive: bool, ground_link_ok: bool) -> LinkStatus:
    """The vehicle and ground links at the tick, as the supervisor watches them: every stream
    with its own time (position, attitude, heartbeat, flight mode), MAVSDK's connection state
    and whether every telemetry task still runs. Each has its own supervisor reason
    (docs/safety.md); before, the attitude, heartbeat and tasks were folded into
    ``t_telemetry_s`` and ``connected`` and the log could not say which had failed."""
    return LinkStatus(t_telemetry_s=tel.t_position_s, armed=tel.armed, connected=tel.connected,
                      ground_link_ok=ground_link_ok, battery_frac=tel.battery_frac,
                      in_air=tel.in_air, t_attitude_s=tel.t_attitude_s,
                      t_heartbeat_s=tel.t_heartbeat_s, t_flight_mode_s=tel.t_flight_mode_s,
                      telemetry_tasks_ok=tasks_alive)
