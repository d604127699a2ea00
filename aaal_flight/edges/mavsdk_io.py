"""MAVSDK plumbing shared by the vehicle link, the ev-bridge and the stub tests: its log routing,
a bounded await that does not wait for a hung native call to cancel, the raw
SET_GPS_GLOBAL_ORIGIN, and the link's error type."""

from __future__ import annotations

import asyncio
import json
import logging

_log = logging.getLogger("aaal.mavsdk")
_mavsdk_logs_routed = False


def route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines to Python logging (``aaal.mavsdk``) instead of stderr, so
    its per-connection debug chatter does not bury the app's output; warnings and errors keep
    their level and show wherever logging is configured to show them."""
    global _mavsdk_logs_routed
    if _mavsdk_logs_routed:
        return
    from mavsdk.logging import LogLevel, log_subscribe

    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO,
              LogLevel.WARN: logging.WARNING, LogLevel.ERROR: logging.ERROR}

    def handler(level, message, file, line) -> bool:
        _log.log(levels.get(level, logging.INFO), "%s", message)
        return True  # handled: MAVSDK prints nothing itself

    log_subscribe(handler)
    _mavsdk_logs_routed = True


async def set_gps_global_origin(system, target_system: int, lat_deg: float, lon_deg: float,
                                alt_m: float) -> None:
    """SET_GPS_GLOBAL_ORIGIN: gives an indoor PX4 (no GNSS) the global origin of its local frame,
    so that it has a global position and a home (PX4 answers with GPS_GLOBAL_ORIGIN). MAVSDK has
    no plugin call for it: sent raw through MavlinkDirect."""
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
    from mavsdk.plugins.mavlink_direct import MavlinkMessage
    fields = {"target_system": int(target_system), "latitude": int(round(lat_deg * 1e7)),
              "longitude": int(round(lon_deg * 1e7)), "altitude": int(round(alt_m * 1000)),
              "time_usec": 0}
    msg = MavlinkMessage(message_name="SET_GPS_GLOBAL_ORIGIN", target_system_id=target_system,
                         target_component_id=1, fields_json=json.dumps(fields))
    await MavlinkDirectAsync(system).send_message(msg)

async def bounded(awaitable, timeout_s: float):
    """``await awaitable`` for at most ``timeout_s``, then :class:`TimeoutError` — without
    waiting for its cancellation to finish. ``asyncio.wait_for`` waits for that, and a MAVSDK
    call whose native side never answers does not finish cancelling: a flight hung for good
    on a disarm after touchdown (seen in the suite under load). The abandoned call is
    cancelled and left to end on its own."""
    task = asyncio.ensure_future(awaitable)
    done, _ = await asyncio.wait({task}, timeout=timeout_s)
    if not done:
        task.cancel()
        task.add_done_callback(_quiet)
        raise TimeoutError(f"no answer within {timeout_s:g} s")
    return task.result()


def _quiet(task: asyncio.Future) -> None:
    """Retrieve an abandoned call's outcome so asyncio does not log it as never retrieved."""
    if not task.cancelled():
        task.exception()


class VehicleLinkError(RuntimeError):
    """The vehicle could not be reached, refused a command, or failed a check."""


