"""The estimator's section of the controller configuration (``[controller.estimator]``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from aaal_flight.estimation.aise import AISEConfig
from aaal_flight.estimation.kf import KFConfig
from aaal_flight.estimation.motion_kf import MotionKFConfig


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
