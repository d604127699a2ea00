"""An in-process stub world (follower + carrier standing on the floor) with its true poses on
Zenoh, and a flight config pointing at it: for app tests that read the stub's state."""

import contextlib

from aaal_flight.follower.config import load_flight_config
from mocap.base.ports import free_tcp_port
from mocap.streams.zenoh_io import loopback_config, open_session
from sim_stub.world import running_stub
from sim_stub.world_streams import PoseStreamConfig, ZenohStreams

# For tests whose subject is not the loop watchdog but that need a whole landing (the log,
# the live view, the ground link, the ULog): a CPU-starved process stalls its control loop
# for 0.25–0.3 s now and then (measured under load, docs/testing.md), which is the
# watchdog's bound (landing.loop_freeze_s): its hold, right as it is, ended those flights
# unlanded. The watchdog's own tests keep the shipped bound.
NOT_THE_WATCHDOG = ("landing.loop_freeze_s=1.0",)


@contextlib.asynccontextmanager
async def in_process_world(*overrides: str, gps: bool = True,
                           params: dict[str, float] | None = None, ulog_dir=None):
    """Yields ``(FlightConfig, follower stub vehicle)``; ``overrides`` go to the config.

    ``ulog_dir``: the stub vehicles write their ULogs there.
    ``gps``: GPS-equipped stub PX4s (the default here); False: the indoor ones, positioned only
    by the external vision they receive (give them ``params`` that make EKF2 fuse it)."""
    zport = free_tcp_port()
    async with running_stub(vehicles=2, gps=gps, params=params) as world:
        if ulog_dir is not None:  # each vehicle's own ULog, closed when the world stops
            world.record_ulog(ulog_dir)
        session = open_session(loopback_config(listen_port=zport))
        world.streams = ZenohStreams(session, ["follower", "carrier", "pad"],
                                     PoseStreamConfig(rate_hz=120.0))
        try:
            follower = world.vehicle("follower")
            cfg = load_flight_config("configs/dry_run.toml", [
                f"vehicle.url={follower.mavsdk_url}",
                f'mocap.zenoh.connect=["tcp/127.0.0.1:{zport}"]',
                "vehicle.takeoff_altitude_m=1.2",
                # by default PX4's position is not the mocap here (a GPS stub)
                "external_vision.enabled=false", *overrides])
            yield cfg, follower
        finally:
            world.streams.close()
            session.close()
