"""An in-process stub world (follower + carrier standing on the floor) with its true poses on
Zenoh, and a flight config pointing at it: for app tests that read the stub's state."""

import contextlib

from aaal_flight.follower.config import load_flight_config
from mocap.base.ports import free_tcp_port
from mocap.streams.zenoh_io import loopback_config, open_session
from sim_stub.world import running_stub
from sim_stub.world_streams import PoseStreamConfig, ZenohStreams


@contextlib.asynccontextmanager
async def in_process_world(*overrides: str):
    """Yields ``(FlightConfig, follower stub vehicle)``; ``overrides`` go to the config."""
    zport = free_tcp_port()
    async with running_stub(vehicles=2, gps=True) as world:
        session = open_session(loopback_config(listen_port=zport))
        world.streams = ZenohStreams(session, ["follower", "carrier", "pad"],
                                     PoseStreamConfig(rate_hz=120.0))
        try:
            follower = world.vehicle("follower")
            cfg = load_flight_config("configs/dry_run.toml", [
                f"vehicle.url={follower.mavsdk_url}",
                f'mocap.zenoh.connect=["tcp/127.0.0.1:{zport}"]',
                "vehicle.takeoff_altitude_m=1.2",
                # a GPS stub: PX4's position is not the mocap here
                "external_vision.enabled=false", *overrides])
            yield cfg, follower
        finally:
            world.streams.close()
            session.close()
