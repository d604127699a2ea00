"""The flight configuration: one TOML file, one frozen dataclass tree (``aaal fly CONFIG``).

Sections: ``[vehicle]`` (MAVSDK link and PX4 parameters), ``[controller]`` (the control core,
docs/control.md), ``[safety]`` (the supervisor, docs/safety.md), ``[source]``, ``[mocap]`` /
``[camera]`` (pose sources), ``[external_vision]``, ``[ground]`` (MQTT ground link), ``[log]``,
``[landing]``.
Unknown keys and out-of-range values are refused at load with the file, the key and what was
expected (``mocap.base.tomlconf``). ``configs/`` holds configurations that fly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from aaal_flight.core.attitude_planner import VehicleModel
from aaal_flight.core.config import ControllerConfig
from aaal_flight.edges.external_vision import ExternalVisionConfig
from aaal_flight.edges.pose_sources import CameraSourceConfig, MocapSourceConfig
from aaal_flight.edges.vehicle_link import VehicleLinkConfig
from aaal_flight.ground.config import GroundLinkConfig
from aaal_flight.log.live import LiveConfig
from aaal_flight.loop.tick import TOUCHDOWN_THRUST_FRAC
from mocap.base.tomlconf import bounds, load, positive
from mocap.streams.zenoh_io import ZenohConfig, unauthenticated_reach
from safety.config import LimitsConfig, SafetyConfig


@dataclass(frozen=True)
class LogConfig:
    dir: str = "logs"
    fsync_period_s: float = field(default=1.0, metadata=bounds(0.05, 60.0))
    # keep every n-th camera frame in the flight log (1: every frame, as aaal replay wants)
    camera_frame_every: int = field(default=1, metadata=bounds(1, 1000))
    # how frames are kept: "jpeg" (q90, small) or "png" (lossless, larger: aaal replay
    # --set camera.… then re-detects them exactly; docs/flight-log.md "Replay")
    camera_format: Literal["jpeg", "png"] = "jpeg"
    # the same channels served live to Foxglove (off by default; aaal_flight/log/live.py)
    live: LiveConfig = field(default_factory=LiveConfig)
    report: bool = True  # render the report plots at the end of the flight


@dataclass(frozen=True)
class LandingConfig:
    """What happens around the landing sequence."""

    # "immediate": start the approach as soon as offboard is on; "operator": wait for the
    # ground link's start_landing (hold position meanwhile)
    start: Literal["immediate", "operator"] = "immediate"
    # after q = 2: thrust (fraction of hover) that sets the follower down on the pad, and how
    # long to wait for PX4's touchdown before asking PX4 to land instead
    touchdown_thrust_frac: float = field(default=TOUCHDOWN_THRUST_FRAC,
                                         metadata=bounds(0.0, 1.0))
    touchdown_timeout_s: float = field(default=3.0, metadata=positive())
    # the loop watchdog thread: a control loop silent for this long is switched to hold from
    # the watchdog thread, without the loop's help (PX4's COM_OF_LOSS_T is the next barrier)
    loop_freeze_s: float = field(default=0.25, metadata=bounds(0.02, 5.0))
    # ... and still silent this long after that hold: the watchdog thread asks PX4 to land (the
    # hold took PX4 out of offboard, so COM_OF_LOSS_T no longer ends it)
    loop_frozen_land_s: float = field(default=3.0, metadata=bounds(0.1, 60.0))
    max_flight_s: float = field(default=180.0, metadata=positive())


def _flight_controller() -> ControllerConfig:
    """The controller's default for a flight: it plans within what the supervisor's default
    limits let through (the cross-check below); the simulator's benchmark vehicle is bolder."""
    lim = LimitsConfig()
    return ControllerConfig(vehicle=VehicleModel(tilt_max_deg=lim.tilt_max_deg,
                                                 thrust_max_norm=lim.thrust_max_norm))


def _flight_mocap() -> MocapSourceConfig:
    """The mocap source's default for a flight: a Zenoh session on this machine only (reaching
    further needs authentication, the cross-check below)."""
    return MocapSourceConfig(zenoh=ZenohConfig(multicast_scouting=False,
                                               listen=("tcp/127.0.0.1:7447",)))


@dataclass(frozen=True)
class FlightConfig:
    source: Literal["mocap", "camera"] = "mocap"
    vehicle: VehicleLinkConfig = field(default_factory=VehicleLinkConfig)
    controller: ControllerConfig = field(default_factory=_flight_controller)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    mocap: MocapSourceConfig = field(default_factory=_flight_mocap)
    camera: CameraSourceConfig = field(default_factory=CameraSourceConfig)
    # the follower's own mocap pose → PX4 ODOMETRY (on the [mocap.zenoh] session settings)
    external_vision: ExternalVisionConfig = field(default_factory=ExternalVisionConfig)
    ground: GroundLinkConfig = field(default_factory=lambda: GroundLinkConfig(enabled=False))
    log: LogConfig = field(default_factory=LogConfig)
    landing: LandingConfig = field(default_factory=LandingConfig)

    def __post_init__(self) -> None:
        # A pose stream anyone on the network can publish to is a remote control of the
        # follower: a flight's Zenoh session authenticates unless it stays on loopback.
        z = self.mocap.zenoh
        if (self.source == "mocap" or self.external_vision.enabled) and \
                not z.allow_unauthenticated and (why := unauthenticated_reach(z)):
            raise ValueError(f"mocap.zenoh: {why} with no authentication; set auth.user and "
                             "auth.password_file (or tls with mutual certificates), or "
                             "allow_unauthenticated = true if that is meant")
        # The controller must plan within what the supervisor lets through; otherwise the
        # supervisor clamps every aggressive command and the compensators integrate the gap.
        cv, lim = self.controller.vehicle, self.safety.limits
        if cv.tilt_max_deg > lim.tilt_max_deg:
            raise ValueError(f"controller.vehicle.tilt_max_deg ({cv.tilt_max_deg:g}) must not "
                             f"exceed safety.limits.tilt_max_deg ({lim.tilt_max_deg:g})")
        if cv.thrust_max_norm > lim.thrust_max_norm:
            raise ValueError(f"controller.vehicle.thrust_max_norm ({cv.thrust_max_norm:g}) must "
                             f"not exceed safety.limits.thrust_max_norm "
                             f"({lim.thrust_max_norm:g})")


def load_flight_config(path: str | Path, overrides: list[str] | None = None) -> FlightConfig:
    return load(FlightConfig, path, overrides)
