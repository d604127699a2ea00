"""The closed-loop tick: controller → supervisor → what was sent back to the compensators.

Pure (no asyncio, sockets or clocks): the flight app and the simulator both call
:class:`~aaal_flight.loop.tick.ClosedLoop` once per control period, so the benchmark judges
exactly what flies.
"""
