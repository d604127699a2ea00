"""Vehicle commands that end a flight (land, kill, disarm, hold): retried, reported, escalated.

A refused end-of-flight command used to be swallowed (``contextlib.suppress``): a PX4 that
refused a land or a kill left the flight in whatever state it was, with nothing in the log and
nothing on the ground link. Now each refusal is reported (``report``: the app's event, which
the log and the operator both get), the command is retried ``tries`` times, and then escalated
where a safer next step exists:

* ``disarm`` refused (PX4 still thinks it is in the air, e.g. on a moving pad) → ``land``: PX4
  lands and disarms by itself (COM_DISARM_LAND);
* ``hold`` refused → ``land``;
* ``kill`` refused → flight termination (MAV_CMD_DO_FLIGHTTERMINATION) when
  ``vehicle.flight_termination`` allows it. MAVSDK's kill is a forced disarm (the force magic
  21196 of MAV_CMD_COMPONENT_ARM_DISARM): it stops the motors in the air too.
* ``land`` refused: nothing safer exists; reported, and the operator decides (kill).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Protocol

from aaal_flight.edges.vehicle_link import VehicleLinkError

ESCALATION = {"disarm": "land", "hold": "land", "kill": "terminate"}


class _Link(Protocol):
    async def land(self) -> None: ...
    async def kill(self) -> None: ...
    async def disarm(self) -> None: ...
    async def hold(self) -> None: ...
    async def terminate(self) -> None: ...


async def command_terminal(link: _Link, action: str, report: Callable[[str, str], None], *,
                           tries: int = 3, retry_s: float = 0.2,
                           flight_termination: bool = False) -> str | None:
    """Send ``action``; on refusal retry, then escalate. Returns the action that PX4 accepted
    (``action`` or its escalation), or None when every one was refused (all reported through
    ``report(kind, text)``)."""
    step: str | None = action
    while step is not None:
        for attempt in range(1, tries + 1):
            try:
                await getattr(link, step)()
                return step
            except VehicleLinkError as exc:
                report("terminal_refused", f"{step} refused by the vehicle "
                                           f"(try {attempt}/{tries}): {exc}")
                if attempt < tries:
                    await asyncio.sleep(retry_s)
        step = ESCALATION.get(step)
        if step == "terminate" and not flight_termination:
            report("terminal_failed", "kill refused and flight termination is not configured "
                                      "(vehicle.flight_termination): the motors may still run")
            return None
        if step is not None:
            report("terminal_escalated", f"escalating to {step}")
    report("terminal_failed", f"{action} and every escalation were refused")
    return None
