"""The loop watchdog: a *thread* that switches the vehicle to hold when the control loop stops
beating, without the loop's (or the event loop's) help.

The control loop calls :meth:`LoopWatchdog.beat` each tick; silent for ``timeout_s``, the
thread calls ``on_freeze`` once (the app's ``hold_nowait``: no await, no event loop needed),
and again only after the loop has beaten again. Setpoints are sent by the loop itself (no
MAVSDK resender), so a dead process leaves nothing streaming and PX4's own offboard-loss
failsafe takes over.

A loop frozen for good is escalated: still silent ``land_after_s`` after the hold, the thread
calls ``on_frozen_long`` once (the app's ``land_nowait``). The hold took PX4 out of offboard,
so COM_OF_LOSS_T no longer applies, and nothing else would ever end the hover (before, the
vehicle hovered for as long as the loop stayed frozen).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class LoopWatchdog:
    """A thread that switches the vehicle to hold when the control loop stops beating."""

    def __init__(self, timeout_s: float, on_freeze: Callable[[], None], *,
                 land_after_s: float | None = None,
                 on_frozen_long: Callable[[], None] | None = None) -> None:
        self.timeout_s = timeout_s
        self._on_freeze = on_freeze
        self.land_after_s = land_after_s
        self._on_frozen_long = on_frozen_long
        self._beat = time.monotonic()
        self._stop = threading.Event()
        self.fired = 0
        self.escalated = 0
        self._armed = False
        self._held_at: float | None = None  # when the hold was sent (None: not holding)
        self._thread = threading.Thread(target=self._run, name="loop-watchdog", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def beat(self) -> None:
        self._beat = time.monotonic()
        self._held_at = None
        self._armed = True

    def disarm(self) -> None:
        self._armed = False
        self._held_at = None

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)

    def _run(self) -> None:
        while not self._stop.wait(self.timeout_s / 5):
            now = time.monotonic()
            if self._armed and now - self._beat > self.timeout_s:
                self._armed = False  # once per freeze; the loop re-arms when it beats again
                self._held_at = now
                self.fired += 1
                self._call(self._on_freeze)
            held_at = self._held_at
            if held_at is not None and self.land_after_s is not None \
                    and self._on_frozen_long is not None and now - held_at > self.land_after_s:
                self._held_at = None  # once per freeze
                self.escalated += 1
                self._call(self._on_frozen_long)

    @staticmethod
    def _call(fn: Callable[[], None]) -> None:
        try:
            fn()
        except Exception:  # noqa: BLE001 - the watchdog must survive anything
            pass
