"""Carrier trajectories: velocity and acceleration are the exact derivatives of the position."""

import math

import numpy as np
import pytest

from mocap.base.tomlconf import ConfigError, build
from sim_stub.carrier import Carrier, CarrierConfig

KINDS = [
    CarrierConfig(kind="hover", center_enu_m=(1.0, 2.0, 1.5)),
    CarrierConfig(kind="circle", radius_m=1.0, omega_rad_s=2.0, ramp_s=3.0),
    CarrierConfig(kind="circle", radius_m=2.5, omega_rad_s=0.7, ramp_s=0.0, phase0_rad=1.0),
    CarrierConfig(kind="figure_eight", radius_m=1.5, omega_rad_s=1.1, ramp_s=2.0),
    CarrierConfig(kind="line", heading_rad=0.6, speed_m_s=2.0, accel_m_s2=1.5, brake_m_s2=3.0,
                  length_m=10.0),
    CarrierConfig(kind="line", speed_m_s=5.0, accel_m_s2=1.0, brake_m_s2=2.0, length_m=3.0),
    CarrierConfig(kind="vertical", amplitude_m=0.3, omega_rad_s=1.7, ramp_s=1.0),
]
TIMES = np.concatenate([np.linspace(0.05, 14.0, 97), [0.5, 2.9, 3.1, 5.2]])


@pytest.mark.parametrize("cfg", KINDS, ids=lambda c: c.kind)
def test_that_velocity_and_acceleration_are_the_numeric_derivatives(cfg):
    car = Carrier(cfg)
    h = 1e-5
    for t in TIMES:
        s, sm, sp = car.sample(t), car.sample(t - h), car.sample(t + h)
        np.testing.assert_allclose((sp.p_enu_m - sm.p_enu_m) / (2 * h), s.v_enu_m_s, atol=1e-6)
        # piecewise-constant acceleration steps (line profile, end of ramp) are avoided by the
        # times chosen; elsewhere the central difference of v is exact to O(h²)
        np.testing.assert_allclose((sp.v_enu_m_s - sm.v_enu_m_s) / (2 * h), s.a_enu_m_s2,
                                   atol=1e-5)


def test_that_the_circle_matches_its_analytic_form_after_the_ramp():
    r, w, tr = 1.0, 2.0, 3.0
    car = Carrier(CarrierConfig(kind="circle", radius_m=r, omega_rad_s=w, ramp_s=tr,
                                center_enu_m=(0.5, -0.5, 1.2)))
    for t in (3.5, 7.0, 11.3):
        s = car.sample(t)
        phi = w * (t - tr / 2)
        np.testing.assert_allclose(s.p_enu_m, [0.5 + r * math.cos(phi), -0.5 + r * math.sin(phi),
                                               1.2], atol=1e-12)
        assert np.linalg.norm(s.v_enu_m_s) == pytest.approx(w * r)
        assert np.linalg.norm(s.a_enu_m_s2) == pytest.approx(w * w * r)
        # centripetal: acceleration points at the centre
        np.testing.assert_allclose(s.a_enu_m_s2, -w * w * (s.p_enu_m - [0.5, -0.5, 1.2]),
                                   atol=1e-12)
    assert car.omega_at(1.5) == pytest.approx(1.0) and car.omega_at(10.0) == w


def test_that_the_carrier_starts_at_rest_with_a_ramp():
    s = Carrier(CarrierConfig(kind="circle", omega_rad_s=3.0, ramp_s=5.0)).sample(0.0)
    np.testing.assert_allclose(s.v_enu_m_s, 0.0)
    np.testing.assert_allclose(s.p_enu_m, [1.0, 0.0, 1.0])


def test_that_the_line_reaches_its_end_and_stops():
    cfg = CarrierConfig(kind="line", heading_rad=math.pi / 2, speed_m_s=2.0, accel_m_s2=1.0,
                        brake_m_s2=2.0, length_m=10.0)
    car = Carrier(cfg)
    top = max(np.linalg.norm(car.sample(t).v_enu_m_s) for t in np.linspace(0, 20, 401))
    assert top == pytest.approx(2.0)
    end = car.sample(30.0)
    np.testing.assert_allclose(end.p_enu_m, [0.0, 10.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(end.v_enu_m_s, 0.0, atol=1e-12)
    # t1 = 2, s1 = 2; brake from 2 m/s at 2 m/s² takes 1 s over 1 m; cruise 7 m in 3.5 s
    assert car.sample(6.0).v_enu_m_s[1] == pytest.approx(1.0)
    assert car.sample(6.0).a_enu_m_s2[1] == pytest.approx(-2.0)


def test_that_a_bad_carrier_kind_is_refused_with_the_key():
    with pytest.raises(ConfigError, match=r"carrier\.kind.*'spiral'.*one of"):
        build(CarrierConfig, {"kind": "spiral"}, source="x.toml", prefix="carrier")
