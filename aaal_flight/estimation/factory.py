"""The estimator named by ``[controller.estimator]``, built for the caller to hand to the
controller (the control core never builds one itself)."""

from __future__ import annotations

import dataclasses

from aaal_flight.estimation.aise import AISE
from aaal_flight.estimation.config import EstimatorConfig
from aaal_flight.estimation.kf import KalmanFilter
from aaal_flight.estimation.motion_kf import MotionKF
from aaal_flight.estimation.passthrough import Passthrough
from aaal_flight.estimation.types import TargetEstimator


def make_estimator(cfg: EstimatorConfig) -> TargetEstimator:
    kind = cfg.kind
    if kind == "ideal":
        return Passthrough()
    if kind == "kf":
        return KalmanFilter(cfg.kf)
    if kind == "aise":
        return AISE(cfg.aise)
    if kind in ("ca", "harmonic"):
        return MotionKF(dataclasses.replace(getattr(cfg, kind), model=kind))
    raise ValueError(f"unknown estimator kind {kind!r}, expected ideal, kf, aise, ca or "
                     "harmonic")
