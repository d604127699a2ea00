"""What goes into one supervisor tick and what comes out (plain numpy arrays and floats).

Frames as everywhere in aaal: world ENU, body FLU, quaternions scalar-first ``(w, x, y, z)``
body → world; times in float seconds of the app's monotonic clock. Input times are the
times the data were *taken* (``None``: never received); the supervisor turns them into ages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from safety.actions import Action, Operator, Reason


@dataclass(frozen=True)
class SupervisorInput:
    """Everything one tick decides from. Garbage is allowed: it is what the tick is for."""

    t_s: float
    # follower state (telemetry or mocap), world ENU / body FLU → world ENU
    p_enu_m: np.ndarray
    v_enu_m_s: np.ndarray
    q_wxyz: np.ndarray
    # the controller's command (attitude planner output R_p and normalized thrust)
    cmd_q_wxyz: np.ndarray
    cmd_thrust_norm: float
    cmd_t_s: float | None  # time of the controller step that made the command
    # when each input was last taken (None: never)
    t_pose_s: float | None = None  # pose measurement used by the estimator (mocap or camera)
    t_camera_s: float | None = None  # last camera frame (checked if camera_required)
    t_marker_s: float | None = None  # last frame with the marker (checked if marker_required)
    t_telemetry_s: float | None = None  # last vehicle position telemetry
    # the rest of the vehicle's telemetry, each on its own (None: never received)
    t_attitude_s: float | None = None  # last finite attitude sample
    t_heartbeat_s: float | None = None  # last HEARTBEAT from the configured autopilot
    t_flight_mode_s: float | None = None  # last flight-mode update
    telemetry_tasks_ok: bool = True  # every telemetry task of the vehicle link still runs
    # the follower's own attitude from mocap (another system than the vehicle's telemetry),
    # where there is one: corroborates an attitude failure (None: not available)
    q_mocap_wxyz: np.ndarray | None = None
    t_mocap_s: float | None = None
    # links, vehicle, logic
    armed: bool = True
    link_ok: bool = True  # MAVLink heartbeat / connection to the vehicle
    ground_link_ok: bool = True
    logic_q: int = 0  # hybrid-logic state q ∈ {0, 1, 2} (seed eqs. 10–12), for the log
    t_landing_start_s: float | None = None  # when the landing sequence began
    estimator_converged: bool = True
    battery_frac: float = math.nan  # remaining, 0..1; NaN: unknown
    # why the pose stream looks interfered with (mocap.streams.tracker.PoseTracker.suspect:
    # a second publisher, a copied id, jumps), or None
    pose_suspect: str | None = None
    # the pad's estimate (the estimator's carrier state; None: none yet), world ENU, for the
    # floor / pad contact checks (safety/floor.py), and why the logic was kept from starting
    # the blind touchdown this tick (safety.floor.touchdown_blocked), or None
    pad_p_enu_m: np.ndarray | None = None
    pad_v_enu_m_s: np.ndarray | None = None
    touchdown_blocked: str | None = None
    # operator (an event of this tick) and process signals (SIGINT/SIGTERM seen)
    operator: Operator = Operator.NONE
    signal_abort: bool = False


@dataclass(frozen=True)
class SupervisorOutput:
    """The decision of one tick: the command to send and why. ``record()`` is for the log.

    ``q_wxyz`` is always finite and unit; ``thrust_norm`` is in [T_min, T_max] unless the
    action is KILL, where it is 0 and the app must disarm (or terminate).
    """

    t_s: float
    action: Action
    q_wxyz: np.ndarray
    thrust_norm: float
    # who made the command: "controller", "hold", "clear" (a land first clearing the carrier),
    # "land" or "kill"
    source: str
    triggers: tuple[Reason, ...]  # active this tick
    activated: tuple[Reason, ...]  # became active this tick
    cleared: tuple[Reason, ...]  # cleared this tick
    measures: dict[str, float] = field(default_factory=dict)  # ages, fence distances, inputs

    def record(self) -> dict[str, Any]:
        """JSON-ready dict of the decision and its reasons (non-finite numbers as strings)."""
        return {
            "t_s": _j(self.t_s),
            "action": self.action.name,
            "source": self.source,
            "q_wxyz": [float(v) for v in self.q_wxyz],
            "thrust_norm": self.thrust_norm,
            "triggers": [r.name for r in self.triggers],
            "messages": [r.message for r in self.triggers],
            "activated": [r.name for r in self.activated],
            "cleared": [r.name for r in self.cleared],
            "measures": {k: _j(v) for k, v in self.measures.items()},
        }


def _j(v: float) -> float | str:
    return v if math.isfinite(v) else str(v)
