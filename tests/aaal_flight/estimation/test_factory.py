"""make_estimator (estimation/factory.py): the kind named by ``[controller.estimator]``, built
with its own sub-table, or a refusal naming the kinds expected."""

from __future__ import annotations

import dataclasses

import pytest

from aaal_flight.estimation.aise import AISE, AISEConfig
from aaal_flight.estimation.config import EstimatorConfig
from aaal_flight.estimation.factory import make_estimator
from aaal_flight.estimation.kf import KalmanFilter, KFConfig
from aaal_flight.estimation.motion_kf import MotionKF, MotionKFConfig
from aaal_flight.estimation.passthrough import Passthrough

# every sub-table away from its default, so that the one handed in can be told apart
CFG = EstimatorConfig(kf=KFConfig(meas_noise_m=0.02), aise=AISEConfig(meas_noise_m=0.03),
                      ca=MotionKFConfig(meas_noise_m=0.04, model="harmonic"),
                      harmonic=MotionKFConfig(meas_noise_m=0.05, model="ca"))


@pytest.mark.parametrize("kind, cls, sub", [
    ("ideal", Passthrough, None), ("kf", KalmanFilter, "kf"), ("aise", AISE, "aise"),
    ("ca", MotionKF, "ca"), ("harmonic", MotionKF, "harmonic"),
])
def test_that_each_kind_is_built_with_its_own_table(kind, cls, sub):
    est = make_estimator(dataclasses.replace(CFG, kind=kind))
    assert type(est) is cls
    if sub is not None:
        assert est.cfg.meas_noise_m == getattr(CFG, sub).meas_noise_m
    if cls is MotionKF:  # the model is the kind's, whatever the sub-table says
        assert est.cfg.model == kind


def test_that_an_unknown_kind_is_refused_with_the_kinds_expected():
    with pytest.raises(ValueError, match=r"unknown estimator kind 'ukf', expected ideal, kf, "
                                         r"aise, ca or harmonic"):
        make_estimator(dataclasses.replace(CFG, kind="ukf"))
