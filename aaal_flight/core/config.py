"""The controller's configuration tree: one frozen dataclass per section (docs/control.md §7).

Load it with ``mocap.base.tomlconf.build(ControllerConfig, table, source=path,
prefix="controller")``;
every field has its unit in its name and its bounds in its metadata.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from aaal_flight.core.ahc import AHCConfig
from aaal_flight.core.attitude_planner import VehicleModel
from aaal_flight.core.hybrid_logic import LogicConfig
from aaal_flight.core.po import POConfig
from aaal_flight.core.position_layer import PositionLayerConfig, funnel_radius_m
from aaal_flight.core.shc import SHCConfig
from aaal_flight.core.velocity_layer import VelocityLayerConfig
from aaal_flight.core.visibility import AcquisitionConfig
from aaal_flight.estimation.config import EstimatorConfig
from mocap.base.tomlconf import bounds, positive


@dataclass(frozen=True)
class CompensatorConfig:
    kind: Literal["po", "shc", "ahc"] = "shc"
    po: POConfig = field(default_factory=POConfig)
    shc: SHCConfig = field(default_factory=SHCConfig)
    ahc: AHCConfig = field(default_factory=AHCConfig)


@dataclass(frozen=True)
class ControllerConfig:
    rate_hz: float = field(default=100.0, metadata=bounds(10.0, 1000.0))
    # a command replaced by the supervisor (a hold) for longer than this makes the
    # compensators start afresh on release: their estimate belongs to a situation that is gone
    override_reset_s: float = field(default=1.0, metadata=positive())
    yaw_mode: Literal["hold_initial", "fixed"] = "hold_initial"
    yaw_enu_rad: float = field(default=0.0, metadata=bounds(-3.1416, 3.1416))
    # how far the follower's own state trails the truth when the controller gets it (EKF2's
    # output lag plus telemetry): e_p uses the position predicted across it, x_f + v_f·lag,
    # else the planar loop centres the lagged position and the true one sits v·lag ahead
    # (5 cm at 1.8 m/s and 30 ms). 15 ms is the middle of the envelope's EKF lag (0–30 ms),
    # so either end is off by at most 15 ms (docs/control.md, "The follower's own lag").
    state_lag_s: float = field(default=0.015, metadata=bounds(0.0, 0.2))
    vehicle: VehicleModel = field(default_factory=VehicleModel)
    logic: LogicConfig = field(default_factory=LogicConfig)
    position: PositionLayerConfig = field(default_factory=PositionLayerConfig)
    velocity: VelocityLayerConfig = field(default_factory=VelocityLayerConfig)
    compensator: CompensatorConfig = field(default_factory=CompensatorConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    # camera-aware acquisition (watch phase, view limit; docs/control.md §9), off by default
    acquisition: AcquisitionConfig = field(default_factory=AcquisitionConfig)

    def __post_init__(self) -> None:
        if self.position.r_touch_m >= self.logic.r_in_m:
            raise ValueError(f"position.r_touch_m ({self.position.r_touch_m}) must be below "
                             f"logic r_in = r_m − Δ/2 ({self.logic.r_in_m:g})")
        r_f = funnel_radius_m(self.position, self.logic.h_a_m, self.logic.r_in_m)
        if r_f > self.logic.touchdown_radius_m:
            # below h_a the funnel must stop the descent before the touchdown radius, else a
            # follower between the two sinks onto the pad without the touchdown committed
            raise ValueError(f"the funnel's radius at h_a ({r_f:.3g} m, from position.r_touch_m, "
                             f"h_funnel_m and logic r_in) must be at most "
                             f"logic.touchdown_radius_m ({self.logic.touchdown_radius_m:g})")
