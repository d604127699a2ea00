"""Fixtures to fly the stub vehicle with the real MAVSDK binding over UDP loopback.

Reusable from other test packages::

    from tests.sim_stub.conftest import mavsdk_system, wait_for
    from sim_stub.world import running_stub

    async with running_stub(vehicles=2) as world:           # free ports, stopped on exit
        async with mavsdk_system(world.vehicles[0].mavsdk_url) as system:
            ...
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Callable

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

from sim_stub.world import StubWorld, running_stub


@contextlib.asynccontextmanager
async def mavsdk_system(url: str, timeout_s: float = 10.0) -> AsyncIterator:
    """A MAVSDK ground station connected to ``url``; yields the autopilot ``System``."""
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise TimeoutError(f"no autopilot on {url} within {timeout_s} s")
        yield system


async def wait_for(cond: Callable[[], bool], timeout_s: float, what: str,
                   poll_s: float = 0.02) -> float:
    """Wait until ``cond()`` is true; returns the time it took, raises on timeout."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(poll_s)
    return time.monotonic() - t0


async def first(agen, timeout_s: float = 5.0, pred: Callable = lambda x: True):
    """First item of a MAVSDK subscription that satisfies ``pred`` (bounded in time)."""
    async def _get():
        async for item in agen:
            if pred(item):
                return item
    return await asyncio.wait_for(_get(), timeout_s)


# Shorter flights for tests: lower takeoff, faster landing, quicker auto-disarm (PX4 params).
FAST_FLIGHT_PARAMS = {"MIS_TAKEOFF_ALT": 1.5, "MPC_LAND_SPEED": 1.2, "COM_DISARM_LAND": 0.5}


@pytest.fixture
async def stub() -> AsyncIterator[StubWorld]:
    """One GPS-equipped follower (system 1) sending to a free port, with
    :data:`FAST_FLIGHT_PARAMS`: the outdoor PX4 the wire and rule tests fly."""
    async with running_stub(vehicles=1, params=FAST_FLIGHT_PARAMS, gps=True) as world:
        yield world


@pytest.fixture
async def stub_pair() -> AsyncIterator[StubWorld]:
    """GPS-equipped follower (system 1) and carrier (system 2), each on its own free port."""
    async with running_stub(vehicles=2, params=FAST_FLIGHT_PARAMS, gps=True) as world:
        yield world


@pytest.fixture
async def indoor_stub() -> AsyncIterator[StubWorld]:
    """One indoor follower (the stub's default: no GNSS, position only from external vision)
    with EKF2 set up for EV as an arena would (EKF2_EV_CTRL = 15, EKF2_HGT_REF = 3)."""
    async with running_stub(vehicles=1, params={**FAST_FLIGHT_PARAMS, **ARENA_EKF2_PARAMS}
                            ) as world:
        yield world


# What an arena sets so that EKF2 fuses the mocap (docs/arena.md).
ARENA_EKF2_PARAMS = {"EKF2_EV_CTRL": 15, "EKF2_HGT_REF": 3, "EKF2_GPS_CTRL": 0,
                     "EKF2_EV_DELAY": 10.0}
