"""The stub world's TOML configuration: vehicles, physics rate, mocap and camera streams.

    physics_hz = 200.0

    [[vehicles]]
    name = "follower"
    system_id = 1
    gcs_port = 14540
    param_overrides = [["COM_OF_LOSS_T", 0.5]]

    [[vehicles]]
    name = "carrier"
    system_id = 2
    gcs_port = 14541
    p0_enu_m = [1.5, 0.0, 0.0]
    quad = { mass_kg = 2.0 }

    [mocap]
    rate_hz = 120.0
    latency_s = 0.008
    position_noise_m = 0.001

Loaded with :func:`mocap.base.tomlconf.load` (unknown keys and out-of-range values are refused with
the file, the key and what was expected). ``aaal-stub run --config FILE [--set KEY=VALUE]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mocap.base.tomlconf import bounds, load
from sim_stub.vehicle_config import StubVehicleConfig, default_configs
from sim_stub.world_streams import CameraStreamConfig, PoseStreamConfig


@dataclass(frozen=True)
class StubConfig:
    physics_hz: float = field(default=200.0, metadata=bounds(50.0, 2000.0))
    vehicles: tuple[StubVehicleConfig, ...] = field(
        default_factory=lambda: tuple(default_configs(2)))
    mocap: PoseStreamConfig = field(default_factory=PoseStreamConfig)
    camera: CameraStreamConfig = field(default_factory=CameraStreamConfig)

    def __post_init__(self) -> None:
        if not self.vehicles:
            raise ValueError("vehicles: at least one vehicle is needed")
        names = [v.name for v in self.vehicles]
        ids = [v.system_id for v in self.vehicles]
        if len(set(names)) != len(names) or len(set(ids)) != len(ids):
            raise ValueError(f"vehicles: names {names} and system ids {ids} must be unique")


def load_stub_config(path: str | Path, overrides: list[str] | None = None) -> StubConfig:
    return load(StubConfig, path, overrides)
