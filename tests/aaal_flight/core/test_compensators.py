"""make_compensator (core/compensators.py): the kind named by the config, or a refusal that
says what was expected."""

from __future__ import annotations

import dataclasses

import pytest

from aaal_flight.core.ahc import AHC
from aaal_flight.core.compensators import make_compensator
from aaal_flight.core.config import CompensatorConfig
from aaal_flight.core.po import ProjectionObserver
from aaal_flight.core.shc import SHC
from aaal_flight.core.velocity_layer import VelocityLayer, VelocityLayerConfig


@pytest.mark.parametrize("kind, cls", [("po", ProjectionObserver), ("shc", SHC), ("ahc", AHC)])
def test_that_the_named_kind_is_built(kind, cls):
    cfg = dataclasses.replace(CompensatorConfig(), kind=kind)
    assert type(make_compensator(cfg, VelocityLayer(VelocityLayerConfig()))) is cls


def test_that_an_unknown_kind_is_refused_with_the_kinds_expected():
    # the config loader refuses it first (test_controller.py); a config built in code is
    # refused here
    cfg = dataclasses.replace(CompensatorConfig(), kind="lqr")
    with pytest.raises(ValueError, match=r"unknown compensator kind 'lqr', expected po, shc "
                                         r"or ahc"):
        make_compensator(cfg, VelocityLayer(VelocityLayerConfig()))
