"""The loop watchdog: a *thread* that switches the vehicle to hold when the control loop stops
beating, without the loop's (or the event loop's) help.

The control loop calls :meth:`LoopWatchdog.beat` each tick; silent for ``timeout_s``, the
thread calls ``on_freeze`` once (the app's ``hold_nowait``: no await, no event loop needed),
and again only after the loop has beaten again. Setpoints are sent by the loop itself (no
MAVSDK resender), so a dead process leaves nothing streaming and PX4's own offboard-loss
failsafe takes over.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class LoopWatchdog:
    """A thread that switches the vehicle to hold when the control loop stops beating."""

    def __init__(self, timeout_s: float, on_freeze: Callable[[], None]) -> None:
        self.timeout_s = timeout_s
        self._on_freeze = on_freeze
        self._beat = time.monotonic()
        self._stop = threading.Event()
        self.fired = 0
        self._armed = False
        self._thread = threading.Thread(target=self._run, name="loop-watchdog", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def beat(self) -> None:
        self._beat = time.monotonic()
        self._armed = True

    def disarm(self) -> None:
        self._armed = False

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)

    def _run(self) -> None:
        while not self._stop.wait(self.timeout_s / 5):
            if self._armed and time.monotonic() - self._beat > self.timeout_s:
                self._armed = False  # once per freeze; the loop re-arms when it beats again
                self.fired += 1
                try:
                    self._on_freeze()
                except Exception:  # noqa: BLE001 - the watchdog must survive anything
                    pass
