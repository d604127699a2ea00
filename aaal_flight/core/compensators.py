"""The compensator named by ``[controller.compensator]``, on the controller's velocity layer."""

from __future__ import annotations

from aaal_flight.core.ahc import AHC
from aaal_flight.core.config import CompensatorConfig
from aaal_flight.core.po import ProjectionObserver
from aaal_flight.core.shc import SHC
from aaal_flight.core.types import Compensator
from aaal_flight.core.velocity_layer import VelocityLayer


def make_compensator(cfg: CompensatorConfig, velocity: VelocityLayer) -> Compensator:
    """PO, SHC or AHC, each given the velocity layer it compensates inside (PO's observer
    (16) uses its γ_v, the SHC/AHC anti-windup filters model it)."""
    kind = cfg.kind
    if kind == "po":
        return ProjectionObserver(cfg.po, velocity)
    if kind == "shc":
        return SHC(cfg.shc, velocity)
    if kind == "ahc":
        return AHC(cfg.ahc, velocity)
    raise ValueError(f"unknown compensator kind {kind!r}, expected po, shc or ahc")
