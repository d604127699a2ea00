"""Every way out of a flight ends in a defined vehicle action: signals before and during the
landing, a failure after take-off, a slow land acknowledgement. Against the in-process stub so
its state and mode history can be read."""

import asyncio
import os
import signal

import pytest

from aaal_flight.edges import vehicle_link
from aaal_flight.follower.app import FlightApp
from aaal_flight.log.writer import read_events
from tests.aaal_flight.follower.stub_world import in_process_world


def _modes(vehicle) -> list[str]:
    return [e.detail.split(" ")[0] for e in vehicle.sim.events if e.kind == "mode"]


def _land_kept(vehicle) -> bool:
    """PX4 entered LAND and nothing took it out of LAND while armed: it is landing still, or
    it set down and disarmed (and then holds on the ground, as PX4 does). On a loaded machine
    the shutdown can take long enough for the whole landing and the disarm to happen first."""
    events = vehicle.sim.events
    start = next((k for k, e in enumerate(events)
                  if e.kind == "mode" and e.detail.split(" ")[0] == "LAND"), None)
    if start is None:
        return False
    for e in events[start + 1:]:
        if e.kind == "disarmed":
            return not vehicle.sim.armed and vehicle.sim.landed
        if e.kind == "mode":
            return False  # out of LAND in the air: a hold, an offboard, ...
    return vehicle.sim.mode.name == "LAND"


async def _settle(vehicle, mode: str, timeout_s: float = 5.0) -> None:
    for _ in range(int(timeout_s / 0.05)):
        if vehicle.sim.mode.name == mode:
            return
        await asyncio.sleep(0.05)


@pytest.mark.slow
async def test_that_a_signal_before_the_landing_stops_the_flight_and_lands(tmp_path):
    async with in_process_world() as (cfg, follower):
        async def gate():  # the operator presses Ctrl-C while the app waits to start
            os.kill(os.getpid(), signal.SIGINT)
            await asyncio.sleep(60)
        app = FlightApp(cfg, log_dir=tmp_path, start_gate=gate)
        result = await asyncio.wait_for(app.run(), 30)
        assert result.reason == "signal: flight stopped"
        await _settle(follower, "LAND")
        assert _land_kept(follower) and "OFFBOARD" not in _modes(follower)
        kinds = [e["kind"] for e in read_events(result.log_dir)]
        assert "shutdown_land" in kinds and kinds[-1] == "summary"


@pytest.mark.slow
async def test_that_a_failure_after_take_off_lands_instead_of_leaving_it_hovering(tmp_path):
    async with in_process_world() as (cfg, follower):
        async def gate():
            raise RuntimeError("the carrier flight ended early")
        result = await FlightApp(cfg, log_dir=tmp_path, start_gate=gate).run()
        assert result.reason.startswith("crash: RuntimeError")
        await _settle(follower, "LAND")
        assert _land_kept(follower)


@pytest.mark.slow
async def test_that_a_slow_land_ack_is_not_overridden_by_the_loop_watchdog(tmp_path,
                                                                          monkeypatch):
    orig_land = vehicle_link.VehicleLink.land

    async def slow_land(self):
        await orig_land(self)  # PX4 accepted LAND, but the ack reaches us 1.5 s later
        await asyncio.sleep(1.5)

    monkeypatch.setattr(vehicle_link.VehicleLink, "land", slow_land)
    # the watchdog at 1.0 s (not 0.25): a loaded machine's stall in the flight before must
    # not fire it; the 1.5 s ack is still longer, so a watchdog that does not stand down
    # during the shutdown fires in it
    async with in_process_world("landing.loop_freeze_s=1.0") as (cfg, follower):
        app = FlightApp(cfg, log_dir=tmp_path)

        async def sigint_in_the_loop():
            while app._t_landing_start is None:
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.5)
            os.kill(os.getpid(), signal.SIGINT)

        task = asyncio.create_task(sigint_in_the_loop())
        result = await app.run()
        task.cancel()
        assert "SIGINT/SIGTERM" in result.reason
        await asyncio.sleep(1.0)
        # the watchdog's hold would take PX4 out of LAND in the air; the hold PX4 enters
        # after its disarm on the ground is PX4's own (seen under load: LAND, then HOLD)
        assert _land_kept(follower), follower.sim.events
        assert app.watchdog.fired == 0


async def _fly_with_command_at_start(cfg, tmp_path, command: str):
    """Run the app with ``landing.start = "operator"`` and give it ``command`` on its operator
    queue once it waits for start_landing; the flight's result."""
    queue: asyncio.Queue = asyncio.Queue()
    app = FlightApp(cfg, log_dir=tmp_path, operator_queue=queue)

    async def command_when_waiting() -> None:
        while app.log is None or "wait_start" not in [e["kind"]
                                                        for e in read_events(app.log.dir)]:
            await asyncio.sleep(0.05)
        await queue.put(command)

    task = asyncio.create_task(command_when_waiting())
    try:
        return await asyncio.wait_for(app.run(), 60)
    finally:
        task.cancel()


@pytest.mark.slow
async def test_that_an_abort_while_waiting_for_start_lands_instead_of_being_dropped(tmp_path):
    async with in_process_world('landing.start="operator"') as (cfg, follower):
        result = await _fly_with_command_at_start(cfg, tmp_path, "abort")
        assert result.reason == "operator abort before the landing started: land"
        await _settle(follower, "LAND")
        assert _land_kept(follower) and "OFFBOARD" not in _modes(follower)
        texts = [e.get("text", "") for e in read_events(result.log_dir)]
        assert "operator: abort (before the landing started)" in texts


@pytest.mark.slow
async def test_that_a_kill_while_waiting_for_start_kills_and_does_not_land_after(tmp_path):
    async with in_process_world('landing.start="operator"') as (cfg, follower):
        result = await _fly_with_command_at_start(cfg, tmp_path, "kill")
        assert result.reason == "operator kill before the landing started"
        await asyncio.sleep(0.5)
        assert not follower.sim.armed and "OFFBOARD" not in _modes(follower)
        kinds = [e["kind"] for e in read_events(result.log_dir)]
        assert "shutdown_land" not in kinds  # a kill is a deliberate final action


@pytest.mark.slow
async def test_that_start_landing_on_the_operator_queue_starts_the_landing(tmp_path):
    async with in_process_world('landing.start="operator"', "landing.max_flight_s=3.0"
                                ) as (cfg, follower):
        await _fly_with_command_at_start(cfg, tmp_path, "start_landing")
        assert "OFFBOARD" in _modes(follower)
