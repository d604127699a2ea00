"""The vehicle's boot-time stamps mapped onto this computer's monotonic clock.

PX4 stamps ATTITUDE_QUATERNION and LOCAL_POSITION_NED with ``time_boot_ms``, the time of the
estimator sample they carry. Stamping a sample when it *arrives* instead makes it late by the
link and scheduling delay, and by more when this computer is busy; a camera image stamped at
its grab is then paired with an attitude from a few milliseconds earlier than the stamp says,
and at the tilt rates of a tracking follower that tilts the ray to the pad by tenths of a
degree per millisecond (docs/flight-app.md, "Camera timing").

The offset ``arrival − boot`` of each sample is the true clock offset plus that sample's delay.
The smallest offset over a window is the sample that came through fastest: its delay is the
link's floor, so ``boot + min offset`` stamps every sample at its estimator time plus that floor
(a constant well under a millisecond on a wired link). The window is long enough that a busy
spell of several seconds does not lift the minimum, and short enough that the drift of two
crystals (tens of ppm) stays far below a millisecond. Pure: times are arguments.
"""

from __future__ import annotations

from collections import deque


class VehicleClock:
    """Maps a vehicle's boot time (s) to the local monotonic clock (s)."""

    def __init__(self, window_s: float = 10.0, reboot_jump_s: float = 1.0) -> None:
        self.window_s = window_s
        self.reboot_jump_s = reboot_jump_s
        # (arrival, offset) with increasing offsets: the front is the window's minimum
        self._min: deque[tuple[float, float]] = deque()
        self._last_boot_s: float | None = None
        self.resets = 0

    def to_local(self, t_boot_s: float, t_arrival_s: float) -> float:
        """The local time of a sample stamped ``t_boot_s`` by the vehicle that arrived at
        ``t_arrival_s``; never later than its arrival."""
        if self._last_boot_s is not None and t_boot_s < self._last_boot_s - self.reboot_jump_s:
            self._min.clear()  # the vehicle rebooted (or its 32-bit ms counter wrapped)
            self.resets += 1
        self._last_boot_s = t_boot_s
        off = t_arrival_s - t_boot_s
        while self._min and self._min[-1][1] >= off:
            self._min.pop()
        self._min.append((t_arrival_s, off))
        while self._min[0][0] < t_arrival_s - self.window_s:
            self._min.popleft()
        return min(t_boot_s + self._min[0][1], t_arrival_s)

    @property
    def offset_s(self) -> float | None:
        """The current offset (local − boot), or None before the first sample."""
        return self._min[0][1] if self._min else None
