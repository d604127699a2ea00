"""The stub world: every stub vehicle stepped together in real time, on each other's surfaces.

A :class:`StubWorld` steps all :class:`sim_stub.mavlink_vehicle.MavlinkVehicle` together at
``physics_hz`` (so the follower can rest on the carrier's moving pad) and has each send its
telemetry at its rates. Times are ``time.monotonic()``, the clock the app and MAVSDK read.

For tests: :func:`running_stub` starts a world on free ports and stops it::

    async with running_stub() as world:
        url = world.vehicles[0].mavsdk_url      # "udpin://127.0.0.1:<port>"
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import socket
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path

import numpy as np

from mocap.base.ports import free_udp_port
from sim_stub.mavlink_vehicle import MavlinkVehicle
from sim_stub.quadrotor import Ground
from sim_stub.vehicle_config import StubVehicleConfig, default_configs
from sim_stub.world_streams import TruePose, pad_pose


class StubWorld:
    """All stub vehicles stepped together in real time at ``physics_hz``.

    The vehicle named ``carrier`` (if any) carries the pad: any other vehicle above its top
    rests on the pad surface and moves with it; a touchdown on the carrier's top outside the
    pad radius is an off-pad crash.
    """

    def __init__(self, configs: list[StubVehicleConfig], physics_hz: float = 200.0,
                 clock: Callable[[], float] = time.monotonic,
                 ulog_dir: str | None = None) -> None:
        self.vehicles = [MavlinkVehicle(c, clock) for c in configs]
        self.recorders: dict[str, object] = {}
        if ulog_dir is not None:
            self.record_ulog(ulog_dir)
        self.physics_dt_s = 1.0 / physics_hz
        self._clock = clock
        self._task: asyncio.Task | None = None
        self._t0 = clock()
        self._sim_t = 0.0
        self.overruns = 0  # ticks where the loop could not keep real time
        # simulated time skipped on those ticks: while the loop is that far behind, the world
        # runs in slow motion against the wall clock, which no real vehicle does; a flight
        # flown through it says little about the app (aaal dry-run warns)
        self.dropped_s = 0.0
        # Zenoh pose/camera publishing (sim_stub.world_streams.ZenohStreams), if attached
        self.streams = None

    def record_ulog(self, ulog_dir: str | Path) -> None:
        """From now on, write each vehicle's own ULog to ``<ulog_dir>/<name>.ulg`` (closed by
        :meth:`stop`), as PX4's logger writes one."""
        from sim_stub.ulog import Px4Recorder
        Path(ulog_dir).mkdir(parents=True, exist_ok=True)
        self.recorders = {v.cfg.name: Px4Recorder(Path(ulog_dir) / f"{v.cfg.name}.ulg",
                                                  v.cfg.name) for v in self.vehicles}

    def close_ulogs(self) -> None:
        """Close every vehicle's ULog (done by :meth:`stop`; safe to call twice)."""
        for rec in self.recorders.values():
            rec.close()
        self.recorders = {}

    def true_poses(self) -> list[TruePose]:
        """Every vehicle's true pose now (and the carrier's pad), stamped on the monotonic clock."""
        t = self._t0 + self._sim_t
        out = [TruePose(v.cfg.name, t, v.sim.state.p_enu_m.copy(), v.sim.state.q_wxyz.copy(),
                        v.sim.state.v_enu_m_s.copy()) for v in self.vehicles]
        with contextlib.suppress(KeyError):
            c = self.vehicle("carrier")
            out.append(pad_pose(c.sim.state.p_enu_m, c.sim.state.q_wxyz, c.sim.state.v_enu_m_s,
                                c.cfg.pad_height_m, t))
        return out

    def vehicle(self, name: str) -> MavlinkVehicle:
        for v in self.vehicles:
            if v.cfg.name == name:
                return v
        raise KeyError(f"no stub vehicle named {name!r}")

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        for v in self.vehicles:
            await loop.create_datagram_endpoint(
                lambda v=v: v, local_addr=(v.cfg.bind_host, v.cfg.bind_port),
                family=socket.AF_INET)
        self._t0 = self._clock()
        for v in self.vehicles:
            v._t0 = self._t0
        self._task = asyncio.create_task(self._run(), name="stub-world")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        for v in self.vehicles:
            if v.transport is not None:
                v.transport.close()
        self.close_ulogs()

    async def __aenter__(self) -> StubWorld:
        await self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.stop()

    def surface_under(self, v: MavlinkVehicle) -> tuple[Ground, float | None]:
        """The surface under ``v`` and, when it is the carrier's top, the distance to the pad."""
        try:
            carrier = self.vehicle("carrier")
        except KeyError:
            carrier = None
        if carrier is not None and carrier is not v:
            c = carrier.sim.state
            pad_z = float(c.p_enu_m[2]) + carrier.cfg.pad_height_m
            d = float(np.hypot(*(v.sim.state.p_enu_m[:2] - c.p_enu_m[:2])))
            if d < carrier.cfg.top_radius_m and v.sim.state.p_enu_m[2] >= pad_z - 0.05:
                return Ground(pad_z, c.v_enu_m_s.copy()), d
        return Ground(0.0), None

    def step(self, t_s: float, dt_s: float) -> None:
        """One physics step of every vehicle (carrier first: the pad moves, then who rests)."""
        order = sorted(self.vehicles, key=lambda v: v.cfg.name != "carrier")
        for v in order:
            ground, d_pad = self.surface_under(v)
            v.sim.step(t_s, dt_s, ground)
            rec = self.recorders.get(v.cfg.name)
            if rec is not None:
                rec.step(t_s, v.sim)  # t_s is the boot time its time_boot_ms counts
            if v.sim.quad.touchdown is not None and d_pad is not None:
                carrier = self.vehicle("carrier")
                if d_pad > carrier.cfg.pad_radius_m:
                    v.sim.report_crash(t_s, f"off-pad touchdown {d_pad:.2f} m from pad centre")

    async def _run(self) -> None:
        dt = self.physics_dt_s
        while True:
            # What arrived while this process was not running is read before the physics
            # catches up: asyncio reads one datagram per socket per loop turn, so after a stall
            # a backlog of setpoints would reach PX4's rules only after the steps it belongs
            # before, and a CPU-starved stub declared an offboard loss the app never caused.
            for v in self.vehicles:
                v.drain_socket()
            now = self._clock() - self._t0
            n = 0
            while self._sim_t + dt <= now:
                self._sim_t += dt
                self.step(self._sim_t, dt)
                n += 1
                if n > 20:  # far behind (CPU starved): drop time rather than spiral
                    self.overruns += 1
                    self.dropped_s += now - self._sim_t
                    self._sim_t = now
                    break
            for v in self.vehicles:
                v.send_due(now)
            if self.streams is not None:
                self.streams.tick(self._t0 + now, self.true_poses())
            await asyncio.sleep(max(0.0, self._sim_t + dt - (self._clock() - self._t0)))



@contextlib.asynccontextmanager
async def running_stub(configs: list[StubVehicleConfig] | None = None, *, vehicles: int = 1,
                       physics_hz: float = 200.0, params: dict[str, float] | None = None,
                       gps: bool | None = None) -> AsyncIterator[StubWorld]:
    """Start a stub world in this event loop on free ports; stop it on exit.

    Without ``configs``: ``vehicles`` default vehicles, each sending to its own free port.
    ``params`` are PX4 parameter overrides for every vehicle. ``gps``: None keeps each
    config's (default: indoors, no GPS); True/False sets every vehicle's.
    """
    if configs is None:
        configs = [dataclasses.replace(c, gcs_port=free_udp_port())
                   for c in default_configs(vehicles)]
    if params:
        configs = [dataclasses.replace(c, param_overrides=(*c.param_overrides, *params.items()))
                   for c in configs]
    if gps is not None:
        configs = [dataclasses.replace(c, gps=gps) for c in configs]
    world = StubWorld(configs, physics_hz=physics_hz)
    await world.start()
    try:
        yield world
    finally:
        await world.stop()
