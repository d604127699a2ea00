"""End-of-flight commands against the stub PX4: a refusal is reported, retried, escalated."""

from __future__ import annotations

from aaal_flight.edges.vehicle_link import VehicleLink, VehicleLinkConfig, VehicleLinkError
from aaal_flight.follower.terminal import command_terminal
from sim_stub.world import running_stub


async def _airborne(link: VehicleLink) -> None:
    await link.wait_healthy()
    await link.arm()
    await link.takeoff(1.5)
    await link.wait_until(lambda: link.telemetry.p_enu_m[2] > 1.3, 15, "take-off")


async def test_that_a_disarm_refused_in_the_air_is_reported_and_escalated_to_land():
    # Before, _terminal swallowed the refusal: PX4 kept hovering and nobody was told.
    said: list[tuple[str, str]] = []
    async with running_stub(vehicles=1, gps=True) as world:
        async with VehicleLink(VehicleLinkConfig(url=world.vehicles[0].mavsdk_url)) as link:
            await _airborne(link)
            done = await command_terminal(link, "disarm", lambda k, t: said.append((k, t)),
                                          tries=2, retry_s=0.05)
            assert done == "land"
            await link.wait_until(lambda: link.telemetry.flight_mode == "LAND", 5.0, "land")
    kinds = [k for k, _ in said]
    assert kinds == ["terminal_refused", "terminal_refused", "terminal_escalated"]
    assert "disarm refused" in said[0][1]


async def test_that_kill_is_a_forced_disarm_and_termination_only_where_configured():
    said: list[tuple[str, str]] = []
    async with running_stub(vehicles=1, gps=True) as world:
        async with VehicleLink(VehicleLinkConfig(url=world.vehicles[0].mavsdk_url)) as link:
            await _airborne(link)
            assert await command_terminal(link, "kill", lambda k, t: said.append((k, t))) \
                == "kill"
            await link.wait_until(lambda: not link.telemetry.armed, 5.0, "disarmed")
    assert said == []


class _RefusesKill:
    """A vehicle whose kill is refused (the stub never refuses one): only the escalation."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    async def kill(self) -> None:
        self.calls.append("kill")
        raise VehicleLinkError("vehicle refused kill: DENIED")

    async def terminate(self) -> None:
        self.calls.append("terminate")


async def test_that_a_refused_kill_terminates_only_where_configured():
    said: list[tuple[str, str]] = []
    v = _RefusesKill()
    assert await command_terminal(v, "kill", lambda k, t: said.append((k, t)), tries=2,
                                  retry_s=0.0) is None
    assert v.calls == ["kill", "kill"] and said[-1][0] == "terminal_failed"
    v = _RefusesKill()
    assert await command_terminal(v, "kill", lambda k, t: None, tries=1, retry_s=0.0,
                                  flight_termination=True) == "terminate"
    assert v.calls == ["kill", "terminate"]
