"""Shared helpers for the mocap tests: bounded waits (free ports: mocap.base.ports)."""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_until(cond: Callable[[], bool], timeout_s: float = 5.0, step_s: float = 0.01,
               each: Callable[[], None] | None = None) -> bool:
    """Poll ``cond`` (calling ``each`` between polls) until true or ``timeout_s`` elapses."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if each is not None:
            each()
        if cond():
            return True
        time.sleep(step_s)
    return cond()
