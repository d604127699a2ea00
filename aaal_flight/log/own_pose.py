"""The follower's own mocap pose in the flight log — kept, never used for control.

The carrier source subscribes to the carrier's body only, so without this the log holds no
mocap of the follower, and PX4's EKF2 (``aaal report --ulog``) could only be compared with the
position the app got *from* EKF2. In a mocap flight (``source = "mocap"`` or PX4 on external
vision) the follower's rigid body (``external_vision.body``) is read through the same ingest
checks as the carrier (:func:`mocap.streams.zenoh_io.checked_subscriber`: malformed payloads,
jumps, flips and far-future stamps are refused and counted by the subscriber) and every accepted
sample is logged three ways by :meth:`~aaal_flight.log.writer.FlightLog.own_pose`: the raw
sample on ``/mocap/<body>`` (capture and receive times), ``/follower/mocap``
(``foxglove.PoseInFrame``) and ``/tf`` (``world`` → ``follower_mocap``).

Nothing here reaches the closed loop: the samples go from the subscriber's own asyncio queue to
the log's queue, and a failure while doing so is counted, never raised into the flight.
"""

from __future__ import annotations

import asyncio
from typing import Any

DRAIN_PERIOD_S = 0.01  # 100 Hz: the subscriber's queue (256) holds > 2 s of a 120 Hz stream


class OwnPoseLog:
    """Drains the accepted samples of ``body`` from a checked :class:`PoseSubscriber` into
    ``log`` (a :class:`~aaal_flight.log.writer.FlightLog`). Run :meth:`run` as a task."""

    def __init__(self, sub: Any, body: str, log: Any) -> None:
        self.sub = sub
        self.body = body
        self.log = log
        self._q = sub.queue(maxsize=256)
        self.logged = 0
        self.errors = 0  # samples that could not be handed to the log (counted, not raised)

    def drain(self) -> int:
        """Hand every queued sample to the log; returns how many."""
        n = 0
        while not self._q.empty():
            msg = self._q.get_nowait()
            if msg.body != self.body:  # the subscriber is per body: a stray one is refused
                self.errors += 1
                continue
            try:
                self.log.own_pose(msg)
            except Exception:  # noqa: BLE001 - the follower's log never stops the flight
                self.errors += 1
                continue
            n += 1
        self.logged += n
        return n

    async def run(self) -> None:
        while True:
            self.drain()
            await asyncio.sleep(DRAIN_PERIOD_S)

    def counters(self) -> dict[str, int]:
        """What came in and what the ingest checks refused (for the flight's summary)."""
        bc = self.sub.body_counters(self.body)
        c = self.sub.counters()
        return {"logged": self.logged, "errors": self.errors, "received": bc.received,
                "rejected": bc.rejected, "future": bc.future, "out_of_order": bc.out_of_order,
                "foreign": bc.foreign, "malformed": c.malformed,
                "handover_dropped": c.handover_dropped}
