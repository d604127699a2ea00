"""The vehicle near the ground (issue 18, item 12): predicted floor / pad contact, the
descent-rate limit by height and the check before the blind touchdown (safety/floor.py)."""

from __future__ import annotations

import dataclasses

import numpy as np

from safety.actions import Action, Reason
from safety.config import FloorConfig, SafetyConfig
from safety.floor import (
    contact_predicted,
    descent_allowed_m_s,
    slow_distance_m,
    surface_under,
    touchdown_blocked,
)
from safety.supervisor import Supervisor
from tests.safety.helpers import healthy

G = 9.81


def fall(sup: Supervisor, z0_m: float, vz0_m_s: float, cmd_thrust: float,
         pad: tuple[float, float] | None = None, t_end_s: float = 4.0):
    """A level vertical point mass flown with the supervisor's output (a = g·T/T_h − g) at
    50 Hz, the controller commanding ``cmd_thrust`` all along; ``pad`` = (z, vz) of a pad
    under it (None: only the floor at z = 0). Returns (closing speed at contact or None,
    actions seen)."""
    hover = sup.cfg.limits.hover_thrust_norm
    z, vz, t, dt = z0_m, vz0_m_s, 0.0, 0.002
    actions: set[Action] = set()
    thrust = cmd_thrust
    pz, pvz = pad if pad is not None else (0.0, 0.0)
    while t < t_end_s:
        if round(t / dt) % 10 == 0:  # a supervisor tick every 20 ms
            extra = {}
            if pad is not None:
                extra = {"pad_p_enu_m": np.array([0.0, 0.0, pz]),
                         "pad_v_enu_m_s": np.array([0.0, 0.0, pvz])}
            out = sup.step(healthy(t, p_enu_m=np.array([0.0, 0.0, z]),
                                   v_enu_m_s=np.array([0.0, 0.0, vz]),
                                   cmd_thrust_norm=cmd_thrust, **extra))
            actions.add(out.action)
            thrust = out.thrust_norm
        vz += (G * thrust / hover - G) * dt
        z += vz * dt
        pz += pvz * dt
        t += dt
        if z <= pz:
            return pvz - vz, actions
    return None, actions


def test_that_a_fast_descent_at_minimum_thrust_is_braked_before_the_floor():
    # Before: a 4 m/s descent at 0.08 thrust got only LIMIT down to z = 0 (contact ~8 m/s).
    sup = Supervisor(SafetyConfig())
    contact, actions = fall(sup, 3.0, -4.0, 0.08)
    cfg = sup.cfg.floor
    assert Action.HOLD in actions
    assert contact is None or contact <= cfg.contact_speed_max_m_s + 0.05, contact


def test_that_a_fast_descent_toward_the_pad_is_braked_before_it():
    # the pad 1 m above the floor: the pad, not the floor, is the surface that counts
    sup = Supervisor(SafetyConfig())
    contact, actions = fall(sup, 2.5, -3.0, 0.1, pad=(1.0, 0.0))
    assert Action.HOLD in actions
    assert contact is None or contact <= sup.cfg.floor.contact_speed_max_m_s + 0.05, contact


def test_that_the_predicted_contact_names_its_reason_and_holds():
    sup = Supervisor(SafetyConfig())
    out = sup.step(healthy(0.0, p_enu_m=np.array([0.0, 0.0, 1.0]),
                           v_enu_m_s=np.array([0.0, 0.0, -3.0]), cmd_thrust_norm=0.08))
    assert Reason.FLOOR_PREDICTED in out.triggers and out.action is Action.HOLD
    assert out.thrust_norm > sup.cfg.limits.hover_thrust_norm  # the brake pushes up
    assert out.measures["surface_height_m"] == 1.0 and out.measures["closing_m_s"] == 3.0


def test_that_a_descent_beyond_the_limit_for_its_height_raises_the_thrust():
    sup = Supervisor(SafetyConfig())
    cfg = sup.cfg.floor
    # 1.4 m up the limit is 1.93 m/s; at 2.0 m/s the brake still makes it (no contact
    # predicted) but the descent is too fast for the height
    out = sup.step(healthy(0.0, p_enu_m=np.array([0.0, 0.0, 1.4]),
                           v_enu_m_s=np.array([0.0, 0.0, -2.0]), cmd_thrust_norm=0.3))
    assert descent_allowed_m_s(cfg, 1.4) < 2.0
    assert Reason.FLOOR_PREDICTED not in out.triggers
    assert Reason.DESCENT_LIMITED in out.triggers and out.action is Action.LIMIT
    assert out.source == "controller" and out.thrust_norm > 0.5
    # within the limit the command passes untouched
    sup = Supervisor(SafetyConfig())
    out = sup.step(healthy(0.0, p_enu_m=np.array([0.0, 0.0, 1.4]),
                           v_enu_m_s=np.array([0.0, 0.0, -1.0]), cmd_thrust_norm=0.3))
    assert out.action is Action.NONE and out.thrust_norm == 0.3


def test_that_the_committed_touchdown_is_not_checked():
    # q = 2: the set-down at 0.6 × hover is meant to touch the pad
    sup = Supervisor(SafetyConfig())
    out = sup.step(healthy(0.0, p_enu_m=np.array([0.0, 0.0, 1.1]),
                           v_enu_m_s=np.array([0.0, 0.0, -1.5]), cmd_thrust_norm=0.3,
                           logic_q=2, pad_p_enu_m=np.array([0.0, 0.0, 1.0]),
                           pad_v_enu_m_s=np.zeros(3)))
    assert out.action is Action.NONE and out.thrust_norm == 0.3


def test_that_the_pad_counts_only_when_the_follower_is_over_it():
    cfg = FloorConfig()
    pad_v = (0.0, 0.0, -0.5)
    over = surface_under(cfg, (0.1, 0.0, 1.5), (0.0, 0.0, -1.0), (0.0, 0.0, 1.0), pad_v)
    assert over.name == "pad" and abs(over.height_m - 0.5) < 1e-12
    assert abs(over.closing_m_s - 0.5) < 1e-12  # the pad sinks too
    beside = surface_under(cfg, (1.0, 0.0, 1.5), (0.0, 0.0, -1.0), (0.0, 0.0, 1.0), pad_v)
    assert beside.name == "floor" and beside.height_m == 1.5
    garbage = surface_under(cfg, (0.0, 0.0, 1.5), (0.0, 0.0, -1.0), (np.nan,) * 3, pad_v)
    assert garbage.name == "floor"


def test_that_the_brake_distance_is_the_hold_laws():
    # a = −k_v·v capped: v₁ = a/k_v = 2 m/s; from 4 to 1 m/s: (16 − 4)/(2·3) + (2 − 1)/1.5
    assert abs(slow_distance_m(4.0, 1.0, 1.5, 3.0) - (2.0 + 1.0 / 1.5)) < 1e-12
    assert abs(slow_distance_m(1.5, 1.0, 1.5, 3.0) - 0.5 / 1.5) < 1e-12
    assert slow_distance_m(0.5, 1.0, 1.5, 3.0) == 0.0
    # integrate the law itself: it takes that distance
    v, d, dt = 4.0, 0.0, 1e-5
    while v > 1.0:
        a = min(1.5 * v, 3.0)
        d += v * dt
        v -= a * dt
    assert abs(d - slow_distance_m(4.0, 1.0, 1.5, 3.0)) < 1e-3


def test_that_contact_is_predicted_only_when_it_would_be_too_fast():
    cfg = FloorConfig()
    slow = surface_under(cfg, (0.0, 0.0, 0.2), (0.0, 0.0, -0.9), None, None)
    assert not contact_predicted(cfg, slow, 1.5)  # slower than the contact speed
    far = surface_under(cfg, (0.0, 0.0, 3.0), (0.0, 0.0, -1.5), None, None)
    assert not contact_predicted(cfg, far, 1.5)
    near = surface_under(cfg, (0.0, 0.0, 0.6), (0.0, 0.0, -1.5), None, None)
    assert contact_predicted(cfg, near, 1.5)


def test_that_the_touchdown_check_needs_the_follower_close_over_the_pad():
    cfg = FloorConfig()
    pad, still = (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)
    assert touchdown_blocked(cfg, (0.05, 0.0, 1.1), (0.0, 0.0, -0.3), pad, still) is None
    assert "offset" in touchdown_blocked(cfg, (0.2, 0.0, 1.1), (0.0, 0.0, -0.3), pad, still)
    assert "height" in touchdown_blocked(cfg, (0.0, 0.0, 1.5), (0.0, 0.0, -0.3), pad, still)
    assert "height" in touchdown_blocked(cfg, (0.0, 0.0, 0.9), (0.0, 0.0, -0.3), pad, still)
    assert "closing" in touchdown_blocked(cfg, (0.0, 0.0, 1.1), (0.0, 0.0, -1.5), pad, still)
    # the pad rising toward a follower at rest closes the gap just the same
    assert "closing" in touchdown_blocked(cfg, (0.0, 0.0, 1.1), still, pad, (0.0, 0.0, 1.0))
    assert touchdown_blocked(cfg, (0.0, 0.0, 1.1), still, None, None) == "no pad estimate"
    assert "not finite" in touchdown_blocked(cfg, (np.nan, 0.0, 1.1), still, pad, still)


def test_that_a_floor_config_contradiction_is_refused():
    import pytest
    with pytest.raises(ValueError, match="descent_max_m_s"):
        FloorConfig(descent_max_m_s=0.5, contact_speed_max_m_s=1.0)
    with pytest.raises(ValueError, match="floor.brake_accel_m_s2"):
        SafetyConfig(floor=FloorConfig(brake_accel_m_s2=4.5),
                     limits=dataclasses.replace(SafetyConfig().limits, thrust_max_norm=0.7))



def test_that_a_floor_hold_stays_while_the_command_would_fall_again():
    sup = Supervisor(SafetyConfig())
    p = np.array([0.0, 0.0, 0.6])
    out = sup.step(healthy(0.0, p_enu_m=p, v_enu_m_s=np.array([0.0, 0.0, -2.0]),
                           cmd_thrust_norm=0.08))
    assert out.action is Action.HOLD
    t = 0.0
    for _ in range(100):  # braked to rest, the command still at minimum thrust: 2 s
        t += 0.02
        out = sup.step(healthy(t, p_enu_m=p, cmd_thrust_norm=0.08))
    assert out.action is Action.HOLD and Reason.FLOOR_PREDICTED in out.triggers
    for _ in range(40):  # a hover command releases it after clear_hold_s
        t += 0.02
        out = sup.step(healthy(t, p_enu_m=p, cmd_thrust_norm=0.5))
    assert out.action < Action.HOLD and Reason.FLOOR_PREDICTED not in out.triggers


def test_that_the_prediction_counts_the_fall_already_under_way():
    # Slow now (0.5 m/s) but flying the thrust minimum: within the reaction time it gains
    # g·(1 − 0.08/0.5)·0.3 s ≈ 2.5 m/s. A prediction at constant speed saw nothing (the
    # fault row descent_to_floor hit the pad at 1.5 m/s with it).
    sup = Supervisor(SafetyConfig())
    sup.prime(0.0, np.array([1.0, 0.0, 0.0, 0.0]), 0.08)
    out = sup.step(healthy(0.02, p_enu_m=np.array([0.0, 0.0, 0.8]),
                           v_enu_m_s=np.array([0.0, 0.0, -0.5]), cmd_thrust_norm=0.08))
    assert Reason.FLOOR_PREDICTED in out.triggers and out.action is Action.HOLD
    # the same state at hover thrust is no conflict
    sup = Supervisor(SafetyConfig())
    sup.prime(0.0, np.array([1.0, 0.0, 0.0, 0.0]), 0.5)
    out = sup.step(healthy(0.02, p_enu_m=np.array([0.0, 0.0, 0.8]),
                           v_enu_m_s=np.array([0.0, 0.0, -0.5]), cmd_thrust_norm=0.5))
    assert Reason.FLOOR_PREDICTED not in out.triggers
    assert touchdown_blocked(FloorConfig(), (0.0, 0.0, 1.1), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0),
                             (0.0, 0.0, 0.0), holding=True) == "supervisor holding"
