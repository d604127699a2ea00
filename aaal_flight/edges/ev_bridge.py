"""``aaal ev-bridge``: mocap → PX4 external vision as its own long-running process.

PX4 indoors has no position but the one the mocap gives it, so the process that feeds it must
outlive the flight app: the app starts, exits, crashes or is killed, and PX4 keeps its position
for the failsafe that then lands it. The bridge

* owns PX4's MAVLink link (``bridge.px4_url``: TELEM2 serial, or UDP) and routes every other
  MAVLink user through itself with MAVSDK's message forwarding (``forward_urls``: the flight app,
  QGroundControl); the app's ``vehicle.url`` listens where the bridge forwards to. The app sees
  the bridge's ODOMETRY on its own link, which is how it checks that EV flows;
* reads the follower body's pose through the same ingest checks as the app
  (:func:`mocap.streams.zenoh_io.checked_subscriber`) and forwards it as ODOMETRY in the shape
  EKF2 fuses (:mod:`aaal_flight.edges.external_vision`);
* once PX4's local position is valid, sets the global origin (SET_GPS_GLOBAL_ORIGIN) so that PX4
  has a home whether or not an app ever runs;
* reports its counters once a second (``on_status``) and at the end.

Asyncio at the edge; the decisions (fresh, new, un-occluded) are the forwarder's.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

from aaal_flight.follower.config import FlightConfig


class EvBridgeError(RuntimeError):
    """The bridge could not open PX4's link or the mocap."""


@dataclass
class BridgeStatus:
    t_s: float = 0.0
    px4_system_id: int | None = None
    rate_hz: float = 0.0
    px4_position: bool = False     # PX4 sends LOCAL_POSITION_NED (valid local position)
    origin_set: bool = False
    counters: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


async def run_bridge(cfg: FlightConfig, *, duration_s: float | None = None,
                     stop: asyncio.Event | None = None,
                     on_status: Callable[[BridgeStatus], None] = lambda s: None,
                     clock: Callable[[], float] = time.monotonic,
                     on_forward: Callable[[object], None] | None = None) -> BridgeStatus:
    """Run until ``stop`` is set (or ``duration_s``); returns the last status. ``on_forward``
    is told each mocap sample sent to PX4 (the live view's poses; it must not raise)."""
    from mavsdk.asyncio import Configuration, ForwardingOption, Mavsdk
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    from aaal_flight.edges.external_vision import ExternalVisionForwarder, direct_odometry_sender
    from aaal_flight.edges.vehicle_link import route_mavsdk_logs, set_gps_global_origin
    from mocap.streams.clock_sync import ClockServer
    from mocap.streams.zenoh_io import checked_subscriber, open_session

    ev, b = cfg.external_vision, cfg.external_vision.bridge
    stop = stop or asyncio.Event()
    route_mavsdk_logs()
    mavsdk = Mavsdk(Configuration.create_manual(1, b.component_id, True))
    session = sub = clock_server = None
    tasks: list[asyncio.Task] = []
    status = BridgeStatus()
    try:
        try:
            await mavsdk.add_any_connection(b.px4_url, ForwardingOption.ON)
            for url in b.forward_urls:
                await mavsdk.add_any_connection(url, ForwardingOption.ON)
        except Exception as exc:  # noqa: BLE001 - MAVSDK's connection errors
            raise EvBridgeError(f"cannot open {b.px4_url!r} or a forward URL: {exc}") from None
        system = await mavsdk.first_autopilot(timeout_s=b.connect_timeout_s)
        if system is None:
            raise EvBridgeError(f"no PX4 autopilot on {b.px4_url!r} within "
                                f"{b.connect_timeout_s:g} s")
        target = await system.get_system_id()
        status.px4_system_id = target
        try:
            session = await asyncio.to_thread(open_session, cfg.mocap.zenoh)
        except Exception as exc:  # noqa: BLE001 - zenoh raises its own error types
            raise EvBridgeError(f"cannot open Zenoh: {exc}") from None
        sub = checked_subscriber(session, keys=cfg.mocap.zenoh.keys, bodies=[ev.body],
                                 clock=clock, cfg=cfg.mocap.plausibility)
        # Mocap bridges on other computers re-base onto this clock (docs/mocap.md, Clocks).
        clock_server = ClockServer(session, cfg.mocap.zenoh.keys, clock=clock)
        fwd = ExternalVisionForwarder(sub.latest, direct_odometry_sender(system, target), ev,
                                      clock=clock, encode=None, on_sent=on_forward)
        tasks.append(asyncio.create_task(fwd.run(), name="ev-forward"))
        t_lpos: list[float] = []

        async def watch_position() -> None:
            async for _ in TelemetryAsync(system).subscribe_position_velocity_ned():
                t_lpos.append(clock())
                del t_lpos[:-1]
        tasks.append(asyncio.create_task(watch_position(), name="ev-px4-position"))
        t0 = clock()
        while not stop.is_set() and (duration_s is None or clock() - t0 < duration_s):
            now = clock()
            status.t_s = now - t0
            status.rate_hz = fwd.rate_hz(now)
            status.px4_position = bool(t_lpos) and now - t_lpos[-1] < 0.5
            status.counters = asdict(fwd.counters)
            if b.set_origin and ev.set_origin and status.px4_position and not status.origin_set:
                await set_gps_global_origin(system, target, ev.origin_lat_deg,
                                            ev.origin_lon_deg, ev.origin_alt_m)
                status.origin_set = True
            for task in tasks:
                if task.done() and not task.cancelled() and task.exception() is not None:
                    raise EvBridgeError(f"{task.get_name()} failed: {task.exception()!r}")
            on_status(status)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 1.0)
        return status
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        for obj in (sub, clock_server):
            if obj is not None:
                with contextlib.suppress(Exception):
                    obj.close()
        if session is not None:
            with contextlib.suppress(Exception):
                session.close()
        with contextlib.suppress(Exception):
            mavsdk.destroy()
