"""A controller assembled from its configuration: the velocity layer, the estimator and the
compensator are built here and handed to :class:`~aaal_flight.core.controller.Controller`."""

from __future__ import annotations

from aaal_flight.core.compensators import make_compensator
from aaal_flight.core.config import ControllerConfig
from aaal_flight.core.controller import Controller
from aaal_flight.core.velocity_layer import VelocityLayer
from aaal_flight.estimation.factory import make_estimator


def make_controller(cfg: ControllerConfig) -> Controller:
    """The controller of ``cfg``; its compensator works on the controller's own velocity
    layer (one object, no copy of its gains)."""
    velocity = VelocityLayer(cfg.velocity)
    return Controller(cfg, velocity=velocity, estimator=make_estimator(cfg.estimator),
                      compensator=make_compensator(cfg.compensator, velocity))
