"""A MAVSDK call that never answers and does not finish cancelling must not hang the app:
``bounded`` gives up at its timeout, where ``asyncio.wait_for`` waits for the cancellation."""

from __future__ import annotations

import asyncio

import pytest

from aaal_flight.edges.vehicle_link import bounded


async def test_that_an_uncancellable_call_is_abandoned_at_the_timeout() -> None:
    release = asyncio.Event()
    cancels = 0

    async def stubborn() -> str:  # as a native call whose answer never comes
        nonlocal cancels
        while not release.is_set():
            try:
                await release.wait()
            except asyncio.CancelledError:
                cancels += 1  # swallowed: the call goes on
        return "late"

    try:
        with pytest.raises(TimeoutError, match="no answer within 0.05 s"):
            await bounded(stubborn(), 0.05)
        await asyncio.sleep(0)  # the cancellation reaches the call …
        assert cancels == 1  # … which was asked to stop, and not waited for
    finally:
        release.set()
        await asyncio.sleep(0)


async def test_that_an_answer_in_time_is_returned() -> None:
    async def quick() -> int:
        return 7

    assert await bounded(quick(), 5.0) == 7
