"""The stub world in its own thread and event loop, so a test or bench can block its own loop
(or time receive events on its own clock) while the vehicle keeps flying and sending."""

from __future__ import annotations

import asyncio
import threading


class StubThread:
    """The stub world in its own thread and event loop (receive times on our clock)."""

    def __init__(self, gps: bool = True) -> None:
        """``gps``: an outdoor (GPS) vehicle by default, as the latency benches and link-stamp
        tests need a position without an external-vision feed."""
        self.gps = gps
        self.world = None
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)

    async def _main(self) -> None:
        from sim_stub.world import running_stub
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with running_stub(vehicles=1, gps=self.gps) as world:
            self.world = world
            self._ready.set()
            await self._stop.wait()

    def start(self) -> None:
        self._thread.start()
        self._ready.wait(20)

    def stop(self) -> None:
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(5)
