"""A land first clears the carrier (issue 18, ``aaal faults`` fence_push q = 0): PX4's LAND
descends straight down, so a follower beside or over the carrier's top is first moved away
from the pad (safety/floor.py ``clear_velocity``, the supervisor's source "clear")."""

from __future__ import annotations

import math

import numpy as np

from safety.actions import Action, Operator, Reason
from safety.config import FloorConfig, SafetyConfig
from safety.floor import clear_velocity
from safety.supervisor import Supervisor
from tests.safety.helpers import healthy

G = 9.81
PAD = (0.0, 0.0, 1.0)
STILL = (0.0, 0.0, 0.0)


def test_that_a_follower_beside_the_carrier_is_sent_away_from_the_pad():
    cfg = FloorConfig()
    vx, vy = clear_velocity(cfg, (0.59, 0.0, 1.9), PAD, STILL)
    assert math.isclose(vx, cfg.clear_speed_m_s) and vy == 0.0
    # relative to a moving pad: its velocity plus the clearing speed away from it
    vx, vy = clear_velocity(cfg, (0.0, -0.3, 1.9), PAD, (0.4, 0.2, 0.0))
    assert math.isclose(vx, 0.4) and math.isclose(vy, 0.2 - cfg.clear_speed_m_s)
    # straight over a moving pad (but not on it): against its motion
    vx, vy = clear_velocity(cfg, (0.0, 0.0, 1.9), PAD, (0.0, 1.0, 0.0))
    assert math.isclose(vx, 0.0, abs_tol=1e-12) and math.isclose(vy, 1.0 - cfg.clear_speed_m_s)


def test_that_the_land_goes_straight_down_when_clear_on_the_pad_or_blind():
    cfg = FloorConfig()
    ring = cfg.carrier_radius_m + cfg.land_clearance_m
    assert clear_velocity(cfg, (ring + 0.01, 0.0, 1.9), PAD, STILL) is None
    assert clear_velocity(cfg, (ring - 0.01, 0.0, 1.9), PAD, STILL) is not None
    # on the pad's touchdown envelope: the land sets it down on the pad
    assert clear_velocity(cfg, (0.1, 0.0, 1.2), PAD, STILL) is None
    assert clear_velocity(cfg, (0.1, 0.0, 1.3), PAD, STILL) is not None  # too high for it
    assert clear_velocity(cfg, (0.5, 0.0, 1.9), None, None) is None
    assert clear_velocity(cfg, (0.5, 0.0, 1.9), (math.nan, 0.0, 1.0), STILL) is None


def _fly_land(sup: Supervisor, x0_m: float, t_end_s: float = 8.0):
    """A point mass flown with the supervisor's output at 50 Hz from (x0, 0, 1.9) m beside a
    still pad at PAD, the operator asking to land at t = 0. Returns the x at which the
    supervisor gave the land to PX4 (its source "land"; None if never), the sources seen and
    the reasons activated."""
    hover = sup.cfg.limits.hover_thrust_norm
    p, v = np.array([x0_m, 0.0, 1.9]), np.zeros(3)
    sources, activated = [], set()
    t, dt = 0.0, 0.02
    while t < t_end_s:
        out = sup.step(healthy(t, p_enu_m=p.copy(), v_enu_m_s=v.copy(), operator=Operator.LAND,
                               pad_p_enu_m=np.array(PAD), pad_v_enu_m_s=np.zeros(3)))
        assert out.action is Action.LAND
        sources.append(out.source)
        activated |= set(out.activated)
        if out.source == "land":
            return float(p[0]), sources, activated
        w, x, y, z = out.q_wxyz
        a = out.thrust_norm / hover * G
        acc = np.array([a * 2 * (x * z + w * y), a * 2 * (y * z - w * x),
                        a * (1 - 2 * (x * x + y * y)) - G])
        for _ in range(10):
            v += acc * dt / 10
            p += v * dt / 10
        t += dt
    return None, sources, activated


def test_that_a_land_beside_the_carrier_first_moves_clear_of_it():
    # fence_push q = 0: 0.59 m off a hovering carrier whose top is 0.6 m wide; before, PX4
    # landed it straight down onto the carrier's edge
    sup = Supervisor(SafetyConfig())
    cfg = sup.cfg.floor
    x_land, sources, activated = _fly_land(sup, 0.59)
    assert sources[0] == "clear" and Reason.LAND_CLEARING in activated
    assert x_land is not None and x_land >= cfg.carrier_radius_m + cfg.land_clearance_m
    # and it stays given to PX4 (latched, as LAND is), even were the pad to come under it
    out = sup.step(healthy(9.0, p_enu_m=np.array([0.2, 0.0, 1.9]), operator=Operator.LAND,
                           pad_p_enu_m=np.array(PAD), pad_v_enu_m_s=np.zeros(3)))
    assert out.source == "land"


def test_that_clearing_is_bounded_in_time():
    # a clearing that cannot succeed (the follower does not move) hands over to PX4's land
    sup = Supervisor(SafetyConfig())
    limit = sup.cfg.floor.clear_max_s
    sources = []
    for i in range(int((limit + 1.0) / 0.02)):
        out = sup.step(healthy(i * 0.02, p_enu_m=np.array([0.3, 0.0, 1.9]),
                               operator=Operator.LAND, pad_p_enu_m=np.array(PAD),
                               pad_v_enu_m_s=np.zeros(3)))
        sources.append((i * 0.02, out.source))
    assert {s for t, s in sources if t <= limit - 0.02} == {"clear"}
    assert sources[-1][1] == "land"


def test_that_a_land_far_from_the_carrier_goes_to_px4_at_once():
    sup = Supervisor(SafetyConfig())
    x_land, sources, _ = _fly_land(sup, 1.5)
    assert x_land == 1.5 and sources == ["land"]


def test_that_the_clearing_direction_is_taken_from_a_pad_away_from_the_origin():
    # the offset in both axes from a pad at (2, −1), away from its centre at clear_speed
    cfg, pad = FloorConfig(), (2.0, -1.0, 1.0)
    vx, vy = clear_velocity(cfg, (2.3, -0.6, 1.9), pad, STILL)  # off (0.3, 0.4): 0.5 m
    assert math.isclose(vx, 0.6 * cfg.clear_speed_m_s) and math.isclose(
        vy, 0.8 * cfg.clear_speed_m_s)
    # straight over a pad moving (0.3, 0.05): against its motion, both components
    v = (0.3, 0.05, 0.0)
    n = math.hypot(v[0], v[1])
    vx, vy = clear_velocity(cfg, (2.0, -1.0, 1.9), pad, v)
    assert math.isclose(vx, v[0] - cfg.clear_speed_m_s * v[0] / n)
    assert math.isclose(vy, v[1] - cfg.clear_speed_m_s * v[1] / n)
    # straight over a still pad: east
    assert clear_velocity(cfg, (2.0, -1.0, 1.9), pad, STILL) == (cfg.clear_speed_m_s, 0.0)


def test_that_a_half_pad_estimate_gives_no_clearing():
    cfg = FloorConfig()
    assert clear_velocity(cfg, (0.5, 0.0, 1.9), PAD, None) is None
    assert clear_velocity(cfg, (0.5, 0.0, 1.9), None, STILL) is None
