"""The loop watchdog thread: hold when the loop stops beating, land when it stays stopped."""

from __future__ import annotations

import threading

from aaal_flight.follower.watchdog import LoopWatchdog


def _wait(ev: threading.Event, timeout_s: float = 10.0) -> bool:
    return ev.wait(timeout_s)


def test_that_a_loop_frozen_for_good_is_escalated_to_a_landing() -> None:
    # Before, the watchdog sent one hold and nothing more: the vehicle hovered for as long as
    # the loop stayed frozen (PX4 out of offboard: COM_OF_LOSS_T no longer applies).
    held, landed = threading.Event(), threading.Event()
    order: list[str] = []
    wd = LoopWatchdog(0.05, lambda: (order.append("hold"), held.set()),
                      land_after_s=0.2, on_frozen_long=lambda: (order.append("land"),
                                                                landed.set()))
    wd.start()
    try:
        wd.beat()  # one beat, then the loop freezes
        assert _wait(held) and _wait(landed)
        assert order == ["hold", "land"] and wd.fired == 1 and wd.escalated == 1
    finally:
        wd.stop()


def test_that_a_loop_that_comes_back_is_not_landed() -> None:
    held, landed = threading.Event(), threading.Event()
    wd = LoopWatchdog(0.05, held.set, land_after_s=5.0, on_frozen_long=landed.set)
    wd.start()
    try:
        wd.beat()
        assert _wait(held)
        stop = threading.Event()

        def beating() -> None:  # the loop is back: it beats every 10 ms for 1 s
            for _ in range(100):
                if stop.wait(0.01):
                    return
                wd.beat()
        th = threading.Thread(target=beating)
        th.start()
        th.join(timeout=10.0)
        wd.disarm()  # the flight ended normally
        assert not landed.is_set() and wd.escalated == 0
    finally:
        wd.stop()
