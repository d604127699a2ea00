"""One stub vehicle's configuration: its MAVLink identity and ports, start pose, PX4 parameters,
stream rates, dynamics, rules and (for the carrier) pad geometry."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from mocap.base.tomlconf import bounds, positive
from sim_stub.mavlink_telemetry import DEFAULT_RATES_HZ
from sim_stub.params import ParamStore
from sim_stub.px4_vehicle import VehicleRules
from sim_stub.quadrotor import QuadrotorParams


@dataclass(frozen=True)
class StubVehicleConfig:
    """One stub vehicle. Ports: ``gcs_port`` is where the ground side (MAVSDK) listens.

    A TOML ``[[vehicles]]`` table of :class:`sim_stub.stub_config.StubConfig`.
    """

    name: str = "follower"
    system_id: int = field(default=1, metadata=bounds(1, 250))
    gcs_host: str = "127.0.0.1"
    gcs_port: int = field(default=14540, metadata=bounds(1, 65535))
    bind_host: str = "127.0.0.1"
    bind_port: int = field(default=0, metadata=bounds(0, 65535))  # the stub's own; 0: any
    p0_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw0_rad: float = field(default=0.0, metadata=bounds(-math.pi, math.pi))
    home_lat_deg: float = field(default=47.397742, metadata=bounds(-90, 90))  # PX4 SITL's
    home_lon_deg: float = field(default=8.545594, metadata=bounds(-180, 180))
    home_alt_m: float = 488.0
    # False (default): an indoor PX4 without GNSS, positioned only by the external vision it
    # receives; True: GPS-aided, with origin and home at home_lat/lon/alt (outdoor tests)
    gps: bool = False
    rates_hz: tuple[tuple[str, float], ...] = ()  # overrides of DEFAULT_RATES_HZ
    param_overrides: tuple[tuple[str, float], ...] = ()
    quad: QuadrotorParams = field(default_factory=QuadrotorParams)
    rules: VehicleRules = field(default_factory=VehicleRules)
    # Carrier pad geometry (used when this vehicle is the carrier): pad top above the
    # vehicle's origin, the pad's radius, and the radius of the carrier's whole top.
    pad_height_m: float = field(default=0.1, metadata=bounds(0.0, 2.0))
    pad_radius_m: float = field(default=0.3, metadata=positive())
    top_radius_m: float = field(default=0.6, metadata=positive())

    def __post_init__(self) -> None:
        unknown = [n for n, _ in self.rates_hz if n not in DEFAULT_RATES_HZ]
        if unknown:
            raise ValueError(f"rates_hz: unknown stream {unknown[0]!r}, expected one of "
                             + ", ".join(DEFAULT_RATES_HZ))
        bad = [n for n, _ in self.param_overrides if n not in ParamStore()]
        if bad:
            raise ValueError(f"param_overrides: unknown parameter {bad[0]!r}")


def default_configs(n: int = 1, base_port: int = 14540) -> list[StubVehicleConfig]:
    """Follower (system 1, port ``base_port``) and, for ``n == 2``, carrier (system 2, +1).

    The carrier starts 1.5 m east of the follower so both can take off from the floor.
    """
    cfgs = [StubVehicleConfig(name="follower", system_id=1, gcs_port=base_port)]
    if n >= 2:
        cfgs.append(StubVehicleConfig(name="carrier", system_id=2, gcs_port=base_port + 1,
                                      p0_enu_m=(1.5, 0.0, 0.0),
                                      quad=QuadrotorParams(mass_kg=2.0)))
    return cfgs
