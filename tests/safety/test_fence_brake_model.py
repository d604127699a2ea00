"""The fence's predicted stop point uses the braking distance of the hold law the supervisor
flies (a = −k_v·v capped at brake_accel), checked by integrating that law (|v|²/2a is far too
short at walking speeds)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safety import geofence
from safety.config import FenceConfig, SafetyConfig
from safety.messages import SupervisorInput
from safety.supervisor import Supervisor


def _stop_distance_by_integration(v0: float, k_v: float, a_max: float) -> float:
    v, d, dt = v0, 0.0, 1e-4
    while v > 1e-6:
        a = min(k_v * v, a_max)
        d += v * dt
        v -= a * dt
    return d


@settings(max_examples=60, deadline=None)
@given(v=st.floats(0.01, 6.0), k_v=st.floats(0.5, 4.0))
def test_that_the_braking_distance_is_the_hold_laws(v, k_v):
    cfg = FenceConfig()
    d = geofence.braking_distance_m(cfg, v, k_v)
    ref = _stop_distance_by_integration(v, k_v, cfg.brake_accel_m_s2)
    assert d == pytest.approx(ref, rel=2e-3, abs=1e-4)
    assert d >= geofence.braking_distance_m(cfg, v) - 1e-12  # never shorter than the old model


def test_that_a_slow_drift_toward_the_fence_holds_before_the_hold_law_would_overrun():
    # 0.6 m/s, 0.75 m inside an east fence with 0.3 m margin: v²/2a + lookahead stops at
    # 0.6·0.3 + 0.072 = 0.25 m (no conflict), the k_v = 1.5 brake needs 0.18 + 0.40 = 0.58 m
    cfg = SafetyConfig()
    x = cfg.fence.x_max_m - 0.75
    old = geofence.check(cfg.fence, x, 0.0, 1.0, 0.6, 0.0, 0.0)
    new = geofence.check(cfg.fence, x, 0.0, 1.0, 0.6, 0.0, 0.0,
                         k_v_per_s=cfg.fallback.hold_k_v_per_s)
    assert not old.conflict and new.conflict
    sup = Supervisor(cfg)
    out = sup.step(SupervisorInput(
        t_s=1.0, p_enu_m=(x, 0.0, 1.0), v_enu_m_s=(0.6, 0.0, 0.0), q_wxyz=(1.0, 0.0, 0.0, 0.0),
        cmd_q_wxyz=(1.0, 0.0, 0.0, 0.0), cmd_thrust_norm=0.5, cmd_t_s=1.0, t_pose_s=1.0,
        t_camera_s=None, t_marker_s=None, t_telemetry_s=1.0, armed=True, link_ok=True,
        ground_link_ok=True, logic_q=1, t_landing_start_s=0.0, estimator_converged=True,
        battery_frac=1.0))
    assert "FENCE_PREDICTED" in [r.name for r in out.triggers]


def test_that_a_nan_velocity_is_still_a_conflict():
    assert geofence.check(FenceConfig(), 0.0, 0.0, 1.0, math.nan, 0.0, 0.0, 1.5).conflict
