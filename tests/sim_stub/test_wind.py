"""Wind: the gust process has its stated spread and correlation, and is reproducible."""

import math

import numpy as np
import pytest

from sim_stub.wind import Wind, WindConfig, wind_force_enu_n


def test_that_gusts_have_the_configured_std_and_mean():
    w = Wind(WindConfig(mean_enu_m_s=(2.0, -1.0, 0.0), gust_std_m_s=0.8, gust_tau_s=0.2),
             np.random.default_rng(0))
    v = np.array([w.step(0.01) for _ in range(40_000)])
    np.testing.assert_allclose(v.mean(axis=0), [2.0, -1.0, 0.0], atol=0.06)
    np.testing.assert_allclose(v.std(axis=0), 0.8, rtol=0.06)
    # lag-tau autocorrelation of a first-order process: e^-1
    g = v[:, 0] - v[:, 0].mean()
    lag = 20
    rho = float(np.mean(g[:-lag] * g[lag:]) / np.var(g))
    assert rho == pytest.approx(math.exp(-1.0), abs=0.06)


def test_that_wind_is_reproducible_for_a_seed_and_zero_without_gusts():
    a = Wind(WindConfig(gust_std_m_s=1.0), np.random.default_rng(5))
    b = Wind(WindConfig(gust_std_m_s=1.0), np.random.default_rng(5))
    np.testing.assert_array_equal([a.step(0.002) for _ in range(10)],
                                  [b.step(0.002) for _ in range(10)])
    calm = Wind(WindConfig(mean_enu_m_s=(1.0, 0.0, 0.0)), np.random.default_rng(0))
    np.testing.assert_array_equal(calm.step(0.1), [1.0, 0.0, 0.0])


def test_that_the_wind_force_is_the_drag_on_the_air_speed():
    np.testing.assert_allclose(wind_force_enu_n(np.array([2.0, 0.0, -1.0]), 1.5, 0.2),
                               [0.6, 0.0, -0.3])
