"""Hybrid landing logic, eqs. (10)–(12) with hysteresis."""

import numpy as np
import pytest

from aaal_flight.core.hybrid_logic import APPROACH, LANDED, SYNC, LogicConfig, next_mode

CFG = LogicConfig(r_m_m=0.3, delta_m=0.1, h_a_m=0.15)  # r_in 0.25, r_out 0.35


@pytest.mark.parametrize("q, e_p, expected", [
    (SYNC, [0.5, 0.0, 1.0], SYNC),          # far: keep synchronizing
    (SYNC, [0.24, 0.0, 1.0], APPROACH),     # inside r_in
    (SYNC, [0.3, 0.0, 1.0], SYNC),          # in the band: no switch
    (APPROACH, [0.3, 0.0, 1.0], APPROACH),  # in the band: no switch back
    (APPROACH, [0.36, 0.0, 1.0], SYNC),     # beyond r_out
    (APPROACH, [0.1, 0.0, 0.14], LANDED),   # touchdown inside the touchdown radius
    (APPROACH, [0.1, 0.0, 0.16], APPROACH), # not yet
    (APPROACH, [0.0, 0.32, 0.10], APPROACH),  # low but outside r_m: no landing
    (APPROACH, [0.0, 0.19, 0.10], APPROACH),  # inside r_m, off the pad: recentre first
    (SYNC, [0.0, 0.0, 0.10], SYNC),         # below h_a: no approach (C_1), never a landing
    (LANDED, [5.0, 5.0, 5.0], LANDED),      # landed is final
])
def test_that_every_transition_follows_the_sets(q, e_p, expected):
    assert next_mode(q, np.array(e_p), CFG) == expected


def test_that_hysteresis_holds_on_a_noisy_boundary():
    rng = np.random.default_rng(1)
    q = SYNC
    switches = 0
    for _ in range(10_000):
        rho = CFG.r_m_m + rng.normal(0.0, 0.01)  # noise well inside the band ±Δ/2
        q_new = next_mode(q, np.array([rho, 0.0, 1.0]), CFG)
        switches += q_new != q
        q = q_new
    assert switches == 0
    # and the same noise around r_in does switch, once, and stays
    for _ in range(1000):
        q_new = next_mode(q, np.array([CFG.r_in_m - 0.03 + rng.normal(0, 0.01), 0, 1.0]), CFG)
        switches += q_new != q
        q = q_new
    assert q == APPROACH and switches == 1


def test_that_a_hysteresis_wider_than_the_radius_is_refused():
    with pytest.raises(ValueError, match="r_in"):
        LogicConfig(r_m_m=0.1, delta_m=0.3)


def test_that_an_unknown_mode_is_refused():
    with pytest.raises(ValueError, match="unknown logic state"):
        next_mode(7, np.zeros(3), CFG)


def test_that_a_landing_needs_a_fresh_measurement():
    low = np.array([0.05, 0.0, 0.10])
    assert next_mode(APPROACH, low, CFG, fresh=False) == APPROACH
    assert next_mode(APPROACH, low, CFG, fresh=True) == LANDED


def test_that_synchronization_holds_until_the_approach_is_allowed():
    over = np.array([0.05, 0.0, 0.8])
    assert next_mode(SYNC, over, CFG, approach_allowed=False) == SYNC
    assert next_mode(SYNC, over, CFG, approach_allowed=True) == APPROACH


def test_that_a_follower_under_the_pad_never_approaches_or_lands():
    under = np.array([0.0, 0.0, -0.6])
    assert next_mode(SYNC, under, CFG) == SYNC  # C_1 needs e_p3 ≥ h_a
    assert next_mode(APPROACH, under, CFG) == SYNC  # not LANDED: back to synchronization
    assert next_mode(APPROACH, np.array([0.0, 0.0, -0.03]), CFG) == LANDED  # on the pad


# every bound a binary fraction, so that a planar error or a gap can sit on it exactly
EXACT = LogicConfig(r_m_m=0.5, delta_m=0.25, h_a_m=0.25, below_tolerance_m=0.125,
                    touchdown_radius_m=0.25)


@pytest.mark.parametrize("q, e_p, expected", [
    (SYNC, [0.375, 0.0, 0.25], APPROACH),     # C_1 closed: ρ = r_in and e_p3 = h_a
    (APPROACH, [0.625, 0.0, 1.0], SYNC),      # ρ = r_out: drifted off
    (APPROACH, [0.0, 0.0, -0.125], LANDED),   # at the below-tolerance: still on the pad
    (APPROACH, [0.0, 0.0, 0.25], APPROACH),   # e_p3 = h_a: not yet touching (e_p3 < h_a)
    (APPROACH, [0.25, 0.0, 0.125], LANDED),   # ρ = r_d counts as over the pad
    (APPROACH, [0.375, 0.0, 0.125], APPROACH),  # within r_m but beyond r_d: not yet
])
def test_that_the_sets_are_closed_or_open_as_the_docstring_says(q, e_p, expected):
    assert next_mode(q, np.array(e_p), EXACT) == expected


def test_that_a_touchdown_radius_beyond_r_m_is_refused():
    with pytest.raises(ValueError, match=r"touchdown_radius_m \(0\.4\) must be at most r_m_m"):
        LogicConfig(r_m_m=0.3, touchdown_radius_m=0.4)
    # at most: r_d = r_m (the thesis' C_2) is allowed
    assert LogicConfig(r_m_m=0.25, touchdown_radius_m=0.25).touchdown_radius_m == 0.25


def test_that_a_hysteresis_of_twice_the_radius_is_refused_with_the_bound():
    # Δ = 2 r_m puts r_in at 0: the approach could never start
    with pytest.raises(ValueError, match=r"must be below 2·r_m_m \(0\.5\)"):
        LogicConfig(r_m_m=0.25, delta_m=0.5)
