"""A short history of the follower's state, to look it up at a measurement's capture time.

A camera image or a mocap sample is taken some tens of milliseconds before the app sees it;
rotating a body-frame measurement into ENU, or adding a relative position to the follower's
position, must use the follower's state *at the capture time* (DESIGN.md: every measurement
carries the time it was taken). Pure: times are arguments.
"""

from __future__ import annotations

import bisect
from collections import deque

import numpy as np

from aaal_flight.core.types import FollowerState
from mocap.base.frames import quat_normalize


class StateHistory:
    """Follower positions and attitudes in time order over the last ``span_s`` seconds.

    Position/velocity and attitude are two series, each sample with its own time (the app
    gives PX4's ``time_boot_ms`` mapped onto its clock, ``vehicle_clock.py``): PX4 sends
    LOCAL_POSITION_NED and ATTITUDE_QUATERNION as separate streams, out of phase. Pairing a
    position sample with "the attitude we had then" stamps that attitude up to one attitude
    period late; at the tilt rates of a tracking follower (100–300 °/s) 10–20 ms is 2–5°,
    which a camera 1 m above the pad turns into 4–9 cm of apparent carrier motion per frame,
    and the estimator into metres per second of apparent carrier velocity
    (measured in the camera dry run, docs/flight-app.md).
    """

    def __init__(self, span_s: float = 1.0, maxlen: int = 2000) -> None:
        self.span_s = span_s
        self._t: deque[float] = deque(maxlen=maxlen)
        self._s: deque[FollowerState] = deque(maxlen=maxlen)  # position/velocity samples
        self._ta: deque[float] = deque(maxlen=maxlen)
        self._q: deque[np.ndarray] = deque(maxlen=maxlen)  # attitude samples
        self.rejected = 0  # samples not newer than the newest of their series (dropped)

    def __len__(self) -> int:
        return len(self._t)

    def add(self, state: FollowerState) -> None:
        """Append a whole state (position, velocity and attitude taken together)."""
        self.add_position(state)
        self.add_attitude(state.t_s, state.q_wxyz)

    def add_position(self, state: FollowerState) -> None:
        """Append a position/velocity sample (its attitude is ignored); one older than the
        newest is ignored (telemetry never goes back)."""
        if not _append(self._t, self._s, state.t_s, state, self.span_s):
            self.rejected += 1

    def add_attitude(self, t_s: float, q_wxyz: np.ndarray) -> None:
        """Append an attitude sample (body FLU → world ENU) with its own time."""
        if not _append(self._ta, self._q, t_s, np.array(q_wxyz, dtype=float), self.span_s):
            self.rejected += 1

    def covers(self, t_s: float) -> bool:
        """True when the attitude series has a sample at or after ``t_s``, so :meth:`at`
        interpolates the attitude rather than hold it (a position past the newest sample is
        extrapolated with its velocity, which is accurate over a few tens of ms)."""
        return bool(self._ta and self._ta[-1] >= t_s)

    def at(self, t_s: float) -> FollowerState | None:
        """The state at ``t_s``: linear interpolation of position and velocity, normalized
        linear interpolation of the attitude on its own series; the newest position
        extrapolated by at most 0.1 s with its velocity, the newest attitude held; ``None``
        before either history or when either is empty."""
        if not self._t or not self._ta:
            return None
        if t_s >= self._t[-1]:
            s = self._s[-1]
            dt = min(t_s - s.t_s, 0.1)
            p, v = s.p_enu_m + dt * s.v_enu_m_s, s.v_enu_m_s
        elif t_s < self._t[0]:
            return None
        else:
            i = bisect.bisect_right(self._t, t_s)
            a, b = self._s[i - 1], self._s[i]
            w = (t_s - a.t_s) / (b.t_s - a.t_s)
            p = (1 - w) * a.p_enu_m + w * b.p_enu_m
            v = (1 - w) * a.v_enu_m_s + w * b.v_enu_m_s
        q = self._attitude_at(t_s)
        return None if q is None else FollowerState(t_s, p, v, q)

    def _attitude_at(self, t_s: float) -> np.ndarray | None:
        if t_s >= self._ta[-1]:
            return self._q[-1]
        if t_s < self._ta[0]:
            return None
        i = bisect.bisect_right(self._ta, t_s)
        qa, qb = self._q[i - 1], self._q[i]
        w = (t_s - self._ta[i - 1]) / (self._ta[i] - self._ta[i - 1])
        if float(qa @ qb) < 0:  # the short arc
            qb = -qb
        return quat_normalize((1 - w) * qa + w * qb)


def _append(ts: deque[float], xs: deque, t_s: float, x, span_s: float) -> bool:
    """Append ``(t_s, x)`` unless not newer than the newest; drop what is older than the span."""
    if ts and t_s <= ts[-1]:
        return False
    ts.append(t_s)
    xs.append(x)
    while ts and ts[0] < t_s - span_s:
        ts.popleft()
        xs.popleft()
    return True
