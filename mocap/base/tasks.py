"""Cancelling asyncio tasks so that they really end (used by the app, its tools and the stub)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Iterable

log = logging.getLogger(__name__)


async def reap(tasks: Iterable[asyncio.Task], *, grace_s: float = 0.5,
               tries: int = 20) -> list[asyncio.Task]:
    """Cancel ``tasks`` and wait until each has ended; return those still running at the end.

    One ``task.cancel()`` is not always enough. On Python 3.11, ``asyncio.wait_for`` returns
    the awaited result when it completes in the same loop turn as the cancellation, and the
    CancelledError is lost (CPython gh-86296, fixed in 3.12); aiomqtt's publish waits through
    it, so a task can live on after its cancel and ``await task`` then waits for good — the
    ground link's sender did, after an acknowledged publish, and the whole suite hung on it.
    So every task still running after ``grace_s`` is cancelled again, ``tries`` times at most
    (then it is logged and left). Outcomes are retrieved, never raised: the tasks' results no
    longer matter to a caller that cancels them.
    """
    tasks = list(tasks)
    pending = {t for t in tasks if not t.done()}
    for _ in range(tries):
        if not pending:
            break
        for t in pending:
            t.cancel()
        _, pending = await asyncio.wait(pending, timeout=grace_s)
    for t in tasks:
        if t.done() and not t.cancelled():
            t.exception()  # retrieved: no "exception was never retrieved" at exit
    if pending:
        log.warning("%d task(s) still running after %d cancellations: %s", len(pending), tries,
                    ", ".join(t.get_name() for t in pending))
    return list(pending)
