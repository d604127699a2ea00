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
from aaal_flight.core.position_layer import PositionLayerConfig
from aaal_flight.core.shc import SHCConfig
from aaal_flight.core.visibility import AcquisitionConfig
from aaal_flight.estimation.aise import AISEConfig
from aaal_flight.estimation.kf import KFConfig
from aaal_flight.estimation.motion_kf import MotionKFConfig
from mocap.base.tomlconf import bounds, positive


@dataclass(frozen=True)
class VelocityLayerConfig:
    """γ_v(e_v) = σ_M(K_v e_v), per axis (seed eq. 18), and the phase lead on the horizontal
    command (aaal_flight/core/lead.py; ``lead_s = 0`` turns it off). Designed for the PX4
    plant's margins: docs/control.md §10."""

    k_v_per_s: tuple[float, float, float] = field(default=(2.5, 2.5, 3.0),
                                                  metadata=positive())
    sat_m_s2: tuple[float, float, float] = field(default=(8.0, 8.0, 6.0), metadata=positive())
    lead_s: float = field(default=0.2, metadata=bounds(0.0, 2.0))
    lead_lag_s: float = field(default=0.05, metadata=bounds(0.005, 1.0))


@dataclass(frozen=True)
class CompensatorConfig:
    kind: Literal["po", "shc", "ahc"] = "shc"
    po: POConfig = field(default_factory=POConfig)
    shc: SHCConfig = field(default_factory=SHCConfig)
    ahc: AHCConfig = field(default_factory=AHCConfig)


@dataclass(frozen=True)
class EstimatorConfig:
    """``ideal`` passes a measured position and velocity through (the simulator's ideal sensing)."""

    kind: Literal["ideal", "kf", "aise", "ca", "harmonic"] = "kf"
    kf: KFConfig = field(default_factory=KFConfig)
    aise: AISEConfig = field(default_factory=AISEConfig)
    # ``ca`` / ``harmonic``: the delay-compensated KF of aaal_flight/estimation/motion_kf.py
    # with that motion model (the sub-table's ``model`` key is overridden by the kind).
    ca: MotionKFConfig = field(default_factory=MotionKFConfig)
    harmonic: MotionKFConfig = field(default_factory=lambda: MotionKFConfig(model="harmonic"))
    # Feed the estimated carrier acceleration forward (eq. 18's â_t) when the estimator
    # estimates one (aise — also gated by aise.accel_feedforward —, ca, harmonic).
    accel_feedforward: bool = True

    @property
    def feeds_forward_accel(self) -> bool:
        if not self.accel_feedforward or self.kind not in ("aise", "ca", "harmonic"):
            return False
        return self.kind != "aise" or self.aise.accel_feedforward


@dataclass(frozen=True)
class ControllerConfig:
    rate_hz: float = field(default=100.0, metadata=bounds(10.0, 1000.0))
    # a command replaced by the supervisor (a hold) for longer than this makes the
    # compensators start afresh on release: their estimate belongs to a situation that is gone
    override_reset_s: float = field(default=1.0, metadata=positive())
    yaw_mode: Literal["hold_initial", "fixed"] = "hold_initial"
    yaw_enu_rad: float = field(default=0.0, metadata=bounds(-3.1416, 3.1416))
    vehicle: VehicleModel = field(default_factory=VehicleModel)
    logic: LogicConfig = field(default_factory=LogicConfig)
    position: PositionLayerConfig = field(default_factory=PositionLayerConfig)
    velocity: VelocityLayerConfig = field(default_factory=VelocityLayerConfig)
    compensator: CompensatorConfig = field(default_factory=CompensatorConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    # camera-aware acquisition (watch phase, view limit; docs/control.md §9), off by default
    acquisition: AcquisitionConfig = field(default_factory=AcquisitionConfig)

    def __post_init__(self) -> None:
        kind = self.compensator.kind
        if kind in ("shc", "ahc"):
            # The harmonic compensators' anti-windup filter copies the velocity layer (its
            # σ_M(K_v ·)); a copy that differs would make them integrate the wrong thing.
            comp = getattr(self.compensator, kind)
            for mine, theirs in (("k_v_per_s", "k_v_model_per_s"),
                                 ("sat_m_s2", "sat_v_model_m_s2")):
                if tuple(getattr(self.velocity, mine)) != tuple(getattr(comp, theirs)):
                    raise ValueError(
                        f"compensator.{kind}.{theirs} {tuple(getattr(comp, theirs))} must equal "
                        f"velocity.{mine} {tuple(getattr(self.velocity, mine))}: set both")
        if self.position.r_touch_m >= self.logic.r_in_m:
            raise ValueError(f"position.r_touch_m ({self.position.r_touch_m}) must be below "
                             f"logic r_in = r_m − Δ/2 ({self.logic.r_in_m:g})")
