"""reap: tasks that swallow a cancellation still end (asyncio.wait_for on Python 3.11)."""

import asyncio

from mocap.base.tasks import reap


async def _stubborn(release: asyncio.Event, swallow: int) -> str:
    """Swallows its first ``swallow`` cancellations, as a task inside 3.11's wait_for can."""
    for _ in range(swallow):
        try:
            await asyncio.sleep(60)
        except asyncio.CancelledError:
            pass
    await release.wait()  # where the ground link's sender waits for the next message
    return "released"


def test_that_a_task_that_swallows_its_cancellations_is_reaped():
    async def scenario():
        release = asyncio.Event()
        t = asyncio.create_task(_stubborn(release, swallow=3))
        await asyncio.sleep(0)
        left = await asyncio.wait_for(reap([t], grace_s=0.01), 5.0)
        return t, left

    t, left = asyncio.run(scenario())
    assert left == [] and t.cancelled()


def test_that_the_plain_cancel_and_await_hangs_on_such_a_task():
    """The pattern reap replaces: one cancel, then await — never returns (bounded here)."""
    async def scenario():
        t = asyncio.create_task(_stubborn(asyncio.Event(), swallow=1))
        await asyncio.sleep(0)
        t.cancel()
        done, _ = await asyncio.wait({t}, timeout=0.3)
        ended = bool(done)
        await reap([t], grace_s=0.01)
        return ended

    assert asyncio.run(scenario()) is False


def test_that_outcomes_are_retrieved_not_raised_and_a_task_that_never_ends_is_returned():
    async def boom():
        raise RuntimeError("boom")

    stop = asyncio.Event()

    async def immortal():
        while not stop.is_set():
            try:
                await asyncio.sleep(60)
            except asyncio.CancelledError:
                pass

    async def scenario():
        a = asyncio.create_task(boom())
        b = asyncio.create_task(immortal())
        await asyncio.sleep(0)
        left = await reap([a, b], grace_s=0.01, tries=3)
        assert a.done() and isinstance(a.exception(), RuntimeError)
        assert left == [b]
        stop.set()  # leave no task behind
        b.cancel()
        await asyncio.wait({b}, timeout=5.0)
        return left

    asyncio.run(scenario())
