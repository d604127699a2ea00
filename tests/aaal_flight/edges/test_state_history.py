"""Follower state at a measurement's capture time."""

import numpy as np

from aaal_flight.core.types import FollowerState
from aaal_flight.edges.state_history import StateHistory

Q0 = np.array([1.0, 0.0, 0.0, 0.0])


def _state(t, x):
    return FollowerState(t, np.array([x, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), Q0)


def test_that_a_past_time_interpolates_between_samples():
    h = StateHistory()
    for k in range(10):
        h.add(_state(0.02 * k, 0.02 * k))
    s = h.at(0.05)
    assert np.isclose(s.p_enu_m[0], 0.05)


def test_that_the_attitude_is_interpolated_on_the_short_arc():
    h = StateHistory()
    yaw = np.pi / 2
    q1 = -np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])  # the same attitude as +q
    h.add(FollowerState(0.0, np.zeros(3), np.zeros(3), Q0))
    h.add(FollowerState(1.0, np.zeros(3), np.zeros(3), q1))
    q = h.at(0.5).q_wxyz
    assert np.isclose(2 * np.arctan2(q[3], q[0]), np.pi / 4)


def test_that_the_newest_is_extrapolated_briefly_and_old_times_are_unknown():
    h = StateHistory(span_s=0.5)
    for k in range(100):
        h.add(_state(0.01 * k, 0.01 * k))
    assert np.isclose(h.at(0.99 + 0.05).p_enu_m[0], 0.99 + 0.05)
    assert np.isclose(h.at(5.0).p_enu_m[0], 0.99 + 0.1)  # capped at 0.1 s
    assert h.at(0.2) is None  # beyond the span
    h.add(_state(0.5, 123.0))  # older than the newest: ignored
    assert np.isclose(h.at(0.99).p_enu_m[0], 0.99)


def _yaw_q(yaw):
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def test_that_the_attitude_comes_from_its_own_stream_not_the_position_sample():
    # positions at 30 Hz carry a stale attitude; the 50 Hz attitude stream is what counts
    h = StateHistory()
    for k in range(4):
        h.add_position(FollowerState(k / 30, np.zeros(3), np.zeros(3), Q0))
    for k in range(6):
        h.add_attitude(k / 50, _yaw_q(k * 0.1))  # yaw 0.1 rad per 20 ms
    q = h.at(0.05).q_wxyz  # between the attitude samples at 0.04 and 0.06
    assert np.isclose(2 * np.arctan2(q[3], q[0]), 0.25, atol=1e-3)


def test_that_the_state_is_unknown_without_an_attitude_and_covers_needs_both_streams():
    h = StateHistory()
    h.add_position(_state(0.0, 0.0))
    h.add_position(_state(0.1, 0.1))
    assert h.at(0.05) is None and not h.covers(0.05)
    h.add_attitude(0.04, Q0)
    assert h.at(0.05) is not None  # the newest attitude held
    assert not h.covers(0.05)  # … which is what covers() reports
    h.add_attitude(0.06, Q0)
    assert h.covers(0.05) and not h.covers(0.11)
