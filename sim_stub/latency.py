"""MAVSDK ``offboard.set_attitude`` → stub receive latency, measured in one process.

The caller's send time is read just before ``await set_attitude(...)``; the stub stamps each
SET_ATTITUDE_TARGET with ``time.monotonic()`` when its datagram arrives. Each setpoint carries
a distinct thrust so the first arrival of each is matched to its send (MAVSDK's own 20 Hz
resends repeat the last value and are ignored). Run by ``python -m sim_stub latency``.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LatencyResult:
    sent: int
    matched: int
    rate_hz: float
    median_ms: float
    p99_ms: float
    max_ms: float


async def measure_set_attitude_latency(count: int = 500, rate_hz: float = 100.0
                                       ) -> LatencyResult:
    """Fly nothing: stream ``count`` attitude setpoints at ``rate_hz`` and time their arrival."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync

    from sim_stub.world import running_stub

    async with running_stub(vehicles=1) as world:
        v = world.vehicles[0]
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as mavsdk:
            await mavsdk.add_any_connection(v.mavsdk_url)
            system = await mavsdk.first_autopilot(timeout_s=10.0)
            if system is None:
                raise TimeoutError("stub not seen by MAVSDK")
            off = OffboardAsync(system)
            sent: dict[float, float] = {}
            period = 1.0 / rate_hz
            t_next = time.monotonic()
            for i in range(count):
                # thrust values exact in float32, all distinct
                thrust = 0.25 + (i % 2048) / 4096.0 + (i // 2048) / 2**20
                t_next += period
                sent[np.float32(thrust).item()] = time.monotonic()
                await off.set_attitude(Attitude(0.0, 0.0, 0.0, thrust))
                await asyncio.sleep(max(0.0, t_next - time.monotonic()))
            await asyncio.sleep(0.2)
            first: dict[float, float] = {}
            for r in v.recorder.attitude_targets:
                th = np.float32(r.fields["thrust_norm"]).item()
                first.setdefault(th, r.t_mono_s)
    lat = np.array([(first[k] - t) * 1e3 for k, t in sent.items() if k in first])
    if lat.size == 0:
        raise RuntimeError("no setpoint arrived at the stub")
    return LatencyResult(count, int(lat.size), rate_hz, float(np.median(lat)),
                         float(np.percentile(lat, 99)), float(lat.max()))
