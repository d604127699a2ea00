"""Messages of the control core: what goes in and out of one controller step.

All vectors are world ENU (m, m/s, m/s²); attitudes are scalar-first quaternions
``(w, x, y, z)`` rotating body FLU into world ENU. Times are float seconds of the app's
monotonic clock; a measurement carries the time it was *taken*.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

# the carrier's measurements and estimates are the estimators' subject (estimation/types.py);
# named here too, as the controller's inputs
from aaal_flight.estimation.types import TargetEstimate, TargetEstimator, TargetMeasurement

__all__ = ["AttitudeThrustCommand", "Compensator", "ControllerRecord", "FollowerState",
           "TargetEstimate", "TargetEstimator", "TargetMeasurement"]


@dataclass(frozen=True)
class FollowerState:
    """The follower's own state (from PX4 telemetry, mocap or the simulator)."""

    t_s: float
    p_enu_m: np.ndarray
    v_enu_m_s: np.ndarray
    q_wxyz: np.ndarray  # body FLU → world ENU


class Compensator(Protocol):
    """Disturbance-acceleration compensator (PO, SHC, AHC): eqs. (16)–(19) and (28)–(32).

    The controller calls, each step, first ``advance`` (integrate the state from the previous
    step to now, holding the inputs of the previous step: zero-order hold), then ``estimate``
    (the compensation â_d to subtract from u_a, eq. 18, which may depend on the current e_v).
    ``sat_excess_m_s2`` is ``u_a_applied − u_a_wanted`` of the previous step (zero when the
    attitude planner did not limit the command): the anti-windup input.
    """

    def advance(self, dt_s: float, e_v_m_s: np.ndarray, sat_excess_m_s2: np.ndarray) -> None: ...

    def estimate(self, e_v_m_s: np.ndarray) -> np.ndarray: ...

    def state(self) -> dict[str, np.ndarray]:
        """Internals for the flight log (names as in the seed)."""
        ...


@dataclass(frozen=True)
class AttitudeThrustCommand:
    """What goes to the safety supervisor and then to PX4 (via MAVSDK, converted to NED/FRD).

    ``thrust_norm`` in [0, 1] is PX4's normalized collective thrust; ``yaw_rate`` is not
    commanded: the yaw is inside the attitude.
    """

    t_s: float
    q_wxyz: np.ndarray  # planned attitude R_p, body FLU → world ENU
    thrust_norm: float
    thrust_n: float
    landed: bool  # q == 2: the app cuts to land/disarm as configured


@dataclass(frozen=True)
class ControllerRecord:
    """Internals of one controller step, for the log and the plots (seed symbols)."""

    t_s: float
    q: int
    e_p: np.ndarray
    e_v: np.ndarray
    u_v: np.ndarray
    u_a: np.ndarray  # after the tilt/thrust limiter
    u_a_wanted: np.ndarray  # before it
    a_d_hat: np.ndarray
    gamma_q: np.ndarray
    target: TargetEstimate
    compensator: dict[str, np.ndarray]
    meas_age_s: float = float("inf")  # age of the newest carrier measurement at t_s
