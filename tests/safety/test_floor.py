"""The vehicle near the ground (issue 18, item 12): predicted floor / pad contact, the
descent-rate limit by height and the check before the blind touchdown (safety/floor.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from safety.actions import Action, Reason
from safety.config import FloorConfig, SafetyConfig
from safety.floor import (
    Surface,
    contact_predicted,
    descent_allowed_m_s,
    descent_thrust_norm,
    hold_needed,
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


def _brake_distance_m(v_m_s: float, v_end_m_s: float, k_v_per_s: float, a_cap_m_s2: float
                      ) -> float:
    """The hold's brake a = −min(k_v·v, a_cap) integrated from v down to v_end (the law itself,
    not its closed form)."""
    d, dt = 0.0, 1e-5
    while v_m_s > v_end_m_s:
        d += v_m_s * dt
        v_m_s -= min(k_v_per_s * v_m_s, a_cap_m_s2) * dt
    return d


@pytest.mark.parametrize("v, v_end, k_v, a_cap", [
    (3.0, 0.5, 2.5, 3.0),  # both phases: capped down to v₁ = 1.2, then linear
    (3.0, 1.7, 2.5, 3.0),  # v_end above v₁: the capped phase only
    (1.0, 0.3, 2.5, 3.0),  # below v₁: the linear law only
])
def test_that_the_slow_distance_is_the_brake_law_integrated(v, v_end, k_v, a_cap):
    assert slow_distance_m(v, v_end, k_v, a_cap) == pytest.approx(
        _brake_distance_m(v, v_end, k_v, a_cap), abs=1e-4)


@pytest.mark.parametrize("v, az", [(0.5, -3.0), (2.0, 1.0), (1.5, 0.0), (1.2, -6.0)])
def test_that_contact_is_predicted_below_the_reaction_and_braking_height(v, az):
    # docstring of contact_predicted: lookahead_s flown at the setpoint's az (world up), then
    # the hold's brake down to the contact speed; unsafe when the surface is nearer than that
    cfg, k_v = FloorConfig(), 2.5
    t, a_close = cfg.lookahead_s, -az
    v1 = v + a_close * t
    assert v1 > cfg.contact_speed_max_m_s  # the case: still too fast after the reaction
    h_star = v * t + 0.5 * a_close * t * t + _brake_distance_m(
        v1, cfg.contact_speed_max_m_s, k_v, cfg.brake_accel_m_s2)
    for h, expected in ((0.98 * h_star, True), (1.02 * h_star, False)):
        s = Surface("floor", h, v, math.nan)
        assert contact_predicted(cfg, s, k_v, az) is expected, (h, h_star)


@pytest.mark.parametrize("v_max, expected", [(1.25, True), (1.28, False)])
def test_that_a_contact_within_the_reaction_time_is_judged_at_its_impact_speed(v_max,
                                                                                expected):
    # 0.1 m above the floor closing at 1 m/s and accelerating at 3 m/s²: contact within the
    # 0.3 s reaction at √(1 + 2·3·0.1) = 1.265 m/s
    cfg = dataclasses.replace(FloorConfig(), contact_speed_max_m_s=v_max,
                              descent_max_m_s=2.0)
    s = Surface("floor", 0.1, 1.0, math.nan)
    assert contact_predicted(cfg, s, 2.5, -3.0) is expected


def test_that_a_held_floor_hold_judges_the_controllers_command():
    cfg, k_v = FloorConfig(), 2.5
    s = Surface("floor", 0.5, 0.5, math.nan)
    assert not contact_predicted(cfg, s, k_v, 2.0)  # braking up now
    assert contact_predicted(cfg, s, k_v, -6.0)  # the command would fall
    assert not contact_predicted(cfg, s, k_v, 0.0)
    assert hold_needed(cfg, s, k_v, az_now_m_s2=2.0, holding=True, az_cmd_m_s2=-6.0)
    assert not hold_needed(cfg, s, k_v, az_now_m_s2=2.0, holding=True, az_cmd_m_s2=0.0)
    assert hold_needed(cfg, s, k_v, az_now_m_s2=2.0, holding=True, az_cmd_m_s2=None)
    assert not hold_needed(cfg, s, k_v, az_now_m_s2=2.0, holding=False, az_cmd_m_s2=-6.0)


@pytest.mark.parametrize("h, frac", [(-0.2, 0.0), (0.0, 0.0), (0.3, 0.2), (0.75, 0.5),
                                     (1.5, 1.0), (4.0, 1.0)])
def test_that_the_descent_limit_grows_linearly_with_height(h, frac):
    cfg = FloorConfig()  # contact speed at the surface, descent_max at descent_slow_height
    lo, hi = cfg.contact_speed_max_m_s, cfg.descent_max_m_s
    h_frac = min(max(h, 0.0), cfg.descent_slow_height_m) / cfg.descent_slow_height_m
    assert h_frac == pytest.approx(frac)
    assert descent_allowed_m_s(cfg, h) == pytest.approx(lo + (hi - lo) * frac)


@pytest.mark.parametrize("closing, tilt", [(1.4, 0.0), (1.4, 0.3), (3.5, 0.3)])
def test_that_the_descent_thrust_brakes_the_excess_through_the_hover_model(closing, tilt):
    cfg, k_v, hover = FloorConfig(), 2.5, 0.45
    s = Surface("floor", 0.3, closing, math.nan)
    excess = closing - descent_allowed_m_s(cfg, 0.3)
    a_up = min(k_v * excess, cfg.brake_accel_m_s2)  # the brake on the excess, capped
    expected = hover * (G + a_up) / (G * math.cos(tilt))
    assert descent_thrust_norm(cfg, s, k_v_per_s=k_v, hover_thrust_norm=hover,
                               tilt_rad=tilt) == pytest.approx(expected)
    slow = Surface("floor", 0.3, 0.5, math.nan)
    assert descent_thrust_norm(cfg, slow, k_v_per_s=k_v, hover_thrust_norm=hover,
                               tilt_rad=tilt) is None


def test_that_a_half_pad_estimate_is_no_pad():
    cfg = FloorConfig()
    p, v, pad = (0.0, 0.0, 1.1), (0.0, 0.0, -0.2), (0.0, 0.0, 1.0)
    assert surface_under(cfg, p, v, pad, None).name == "floor"
    assert surface_under(cfg, p, v, None, (0.0, 0.0, 0.0)).name == "floor"
    assert touchdown_blocked(cfg, p, v, pad, None) == "no pad estimate"
    assert touchdown_blocked(cfg, p, v, None, (0.0, 0.0, 0.0)) == "no pad estimate"
    assert touchdown_blocked(cfg, p, v, pad, (0.0, 0.0, math.nan)) == "no pad estimate"


def test_that_the_pad_offset_is_taken_in_both_horizontal_axes():
    cfg = FloorConfig()  # carrier radius 0.6 m, touchdown offset 0.15 m
    pad, still = (2.0, -1.0, 1.0), (0.0, 0.0, 0.0)
    for p in ((2.0, -0.3, 1.2), (2.7, -1.0, 1.2), (1.3, -1.0, 1.2)):
        assert surface_under(cfg, p, still, pad, still).name == "floor"
    over = surface_under(cfg, (2.3, -1.4, 1.2), still, pad, still)
    assert over.name == "pad" and over.offset_m == pytest.approx(0.5)
    assert touchdown_blocked(cfg, (2.05, -0.95, 1.1), still, pad, still) is None
    assert touchdown_blocked(cfg, (2.0, -0.8, 1.1), still, pad, still) == \
        "offset 0.20 m from the pad"
    assert touchdown_blocked(cfg, (1.8, -1.0, 1.1), still, pad, still) == \
        "offset 0.20 m from the pad"


def test_that_the_touchdown_closing_speed_is_relative_to_the_pad():
    cfg = FloorConfig()  # at most 0.6 m/s either way
    pad = (0.0, 0.0, 1.0)
    # both sinking at 1 m/s: the gap holds
    assert touchdown_blocked(cfg, (0.0, 0.0, 1.1), (0.0, 0.0, -1.0), pad,
                             (0.0, 0.0, -1.0)) is None
    # the follower sinks, the pad rises: closing at 0.8 m/s, said with its sign
    assert touchdown_blocked(cfg, (0.0, 0.0, 1.1), (0.0, 0.0, -0.4), pad,
                             (0.0, 0.0, 0.4)) == "closing at 0.80 m/s"
    # rising away from it as fast
    assert touchdown_blocked(cfg, (0.0, 0.0, 1.1), (0.0, 0.0, 0.4), pad,
                             (0.0, 0.0, -0.4)) == "closing at -0.80 m/s"
    assert touchdown_blocked(cfg, (0.0, 0.0, math.inf), (0.0, 0.0, 0.0), pad,
                             (0.0, 0.0, 0.0)) == "follower state not finite"


def test_that_the_floor_height_is_taken_from_the_configured_floor():
    cfg = dataclasses.replace(FloorConfig(), floor_z_m=-0.5)
    s = surface_under(cfg, (0.0, 0.0, 1.0), (0.0, 0.0, -0.3), None, None)
    assert s.name == "floor" and s.height_m == pytest.approx(1.5)
    assert s.closing_m_s == pytest.approx(0.3) and math.isnan(s.offset_m)
