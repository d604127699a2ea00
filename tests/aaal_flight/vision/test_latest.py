"""Newest-first hand-over: a busy detector gets the newest frame, never a backlog."""

import asyncio
import threading

from aaal_flight.vision.latest import LatestSlot


def test_that_an_untaken_frame_is_replaced_by_the_newer_one():
    slot: LatestSlot[int] = LatestSlot()
    for i in range(5):
        slot.put(i)
    assert slot.take() == 4 and slot.take() is None
    assert slot.dropped == 4 and slot.received == 5


async def test_that_a_slow_consumer_sees_only_the_newest_frames_from_a_thread():
    slot: LatestSlot[int] = LatestSlot()
    slot.bind(asyncio.get_running_loop())
    n = 200
    done = threading.Event()

    def producer():
        for i in range(n):
            slot.put(i)
            done.wait(0.0005)

    th = threading.Thread(target=producer)
    th.start()
    got = []
    while not got or got[-1] != n - 1:
        got.append(await asyncio.wait_for(slot.get(), 5.0))
        await asyncio.sleep(0.005)  # a slow detector
    th.join()
    assert got == sorted(got) and len(set(got)) == len(got)  # in order, never a repeat
    assert slot.dropped > 0 and slot.dropped + len(got) == n
