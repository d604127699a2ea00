"""What ``aaal camera-check`` measures: the camera as the flight will use it, on a static pad.

* **Capture**: achieved frame rate, frames dropped or late, what the driver granted.
* **Detection**: the share of frames in which the pad is found, and the pose noise — the
  spread of the pad's position in the camera frame while nothing moves (a figure for the
  estimator's measurement noise, docs/estimation.md).
* **Device latency** (``--latency``): the delay between a frame's exposure and the time the
  app gives it (driver stamp or read time). Method (docs/vision.md): the follower is rocked by
  hand over the static pad while its attitude streams from PX4. Each detection is placed in
  the world with the follower's attitude at ``t_frame − δ`` (eq. of
  :func:`aaal_flight.vision.world.pad_position_world`); only the true delay makes the static
  pad stand still, so the estimate is the δ that minimises the pad's world-position spread,
  found on a 1 ms grid and refined by a parabola through the three best points.

Pure: frames, detections and follower states come in with their times.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from aaal_flight.core.types import FollowerState
from aaal_flight.vision.world import pad_position_world


@dataclass(frozen=True)
class Sighting:
    """One detection: the frame's time as the app has it, the pad in the body and camera
    frames (m)."""

    t_frame_s: float
    p_pad_body_m: np.ndarray
    p_pad_cam_m: np.ndarray


@dataclass(frozen=True)
class LatencyEstimate:
    latency_s: float  # add this to camera.capture.device_latency_s
    spread_m: float  # RMS of the pad's world position about its mean at that latency
    spread_at_zero_m: float  # the same with no correction: what the latency costs
    used: int  # sightings with a follower state at every tried δ
    curve: tuple[tuple[float, float], ...]  # (δ s, spread m) on the grid

    def as_dict(self) -> dict[str, float | int]:
        return {"latency_s": self.latency_s, "spread_m": self.spread_m,
                "spread_at_zero_m": self.spread_at_zero_m, "used": self.used}


def pose_noise_m(sightings: Sequence[Sighting]) -> float | None:
    """RMS spread of the pad position in the camera frame (static pad and camera), m."""
    if len(sightings) < 2:
        return None
    p = np.array([s.p_pad_cam_m for s in sightings])
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))


def world_spread_m(sightings: Sequence[Sighting],
                   state_at: Callable[[float], FollowerState | None], delta_s: float
                   ) -> tuple[float, int]:
    """RMS spread of the pad's world position when each sighting uses the follower state at
    ``t_frame − delta_s``; and how many sightings had a state."""
    pts = []
    for s in sightings:
        st = state_at(s.t_frame_s - delta_s)
        if st is not None:
            pts.append(pad_position_world(st.p_enu_m, st.q_wxyz, s.p_pad_body_m))
    if len(pts) < 3:
        return math.inf, len(pts)
    p = np.array(pts)
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1)))), len(pts)


def estimate_latency(sightings: Sequence[Sighting],
                     state_at: Callable[[float], FollowerState | None],
                     max_s: float = 0.2, step_s: float = 0.001) -> LatencyEstimate:
    """The δ in [0, max_s] that makes the static pad stand still (module docstring).

    Only sightings whose state exists at every δ of the grid count, so every point of the
    curve is taken over the same frames."""
    grid = np.arange(0.0, max_s + step_s / 2, step_s)
    usable = [s for s in sightings
              if state_at(s.t_frame_s) is not None and state_at(s.t_frame_s - max_s)
              is not None]
    if len(usable) < 10:
        raise ValueError(f"{len(usable)} sightings with the follower's state over the whole "
                         f"{max_s * 1000:.0f} ms window: need 10 or more (is the attitude "
                         "streaming, and the pad in view?)")
    spreads = np.array([world_spread_m(usable, state_at, d)[0] for d in grid])
    i = int(np.argmin(spreads))
    best = float(grid[i])
    if 0 < i < len(grid) - 1:  # vertex of the parabola through the three best points
        y0, y1, y2 = spreads[i - 1], spreads[i], spreads[i + 1]
        den = y0 - 2 * y1 + y2
        if den > 0:
            best += 0.5 * step_s * (y0 - y2) / den
    return LatencyEstimate(best, world_spread_m(usable, state_at, best)[0], float(spreads[0]),
                           len(usable), tuple(zip(grid.tolist(), spreads.tolist(),
                                                  strict=True)))
