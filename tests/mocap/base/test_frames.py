"""ENU/FLU ↔ NED/FRD: the one helper both the vehicle link and the stub vehicle use."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from mocap.base import frames


def _rand_quat(a: float, b: float, c: float, d: float) -> np.ndarray:
    q = np.array([a, b, c, d])
    return frames.quat_normalize(q)


quat_st = st.tuples(*[st.floats(-1, 1) for _ in range(4)]).filter(
    lambda t: sum(x * x for x in t) > 1e-3)


def test_that_east_north_up_maps_to_north_east_down():
    assert np.allclose(frames.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    assert np.allclose(frames.ned_to_enu(frames.enu_to_ned([1.0, 2.0, 3.0])), [1.0, 2.0, 3.0])


def test_that_level_nose_east_in_enu_is_yaw_90_deg_in_ned():
    q_ned = frames.quat_enu_flu_to_ned_frd(np.array([1.0, 0, 0, 0]))
    r = frames.quat_to_rotmat(q_ned)
    # body forward (FRD x) points east in NED: (0, 1, 0); body down points down.
    assert np.allclose(r @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(r @ [0, 0, 1], [0, 0, 1])


@given(quat_st)
def test_that_attitude_conversion_maps_every_body_vector_consistently(t):
    q_enu = _rand_quat(*t)
    q_ned = frames.quat_enu_flu_to_ned_frd(q_enu)
    v_flu = np.array([0.3, -1.2, 0.7])
    world_enu = frames.quat_to_rotmat(q_enu) @ v_flu
    world_ned = frames.quat_to_rotmat(q_ned) @ frames.flu_to_frd(v_flu)
    assert np.allclose(frames.enu_to_ned(world_enu), world_ned, atol=1e-9)
    back = frames.quat_ned_frd_to_enu_flu(q_ned)
    assert np.isclose(abs(back @ q_enu), 1.0, atol=1e-9)  # q and -q are one attitude


@given(quat_st)
def test_that_rotmat_and_quaternion_round_trip(t):
    q = _rand_quat(*t)
    back = frames.rotmat_to_quat(frames.quat_to_rotmat(q))
    assert np.isclose(abs(back @ q), 1.0, atol=1e-9)  # q and -q are one attitude


@pytest.mark.parametrize("yaw_enu, yaw_ned", [(0.0, np.pi / 2), (np.pi / 2, 0.0),
                                               (np.pi, -np.pi / 2), (-np.pi / 2, np.pi)])
def test_that_yaw_conversion_matches_compass_headings(yaw_enu, yaw_ned):
    got = frames.yaw_enu_to_ned(yaw_enu)
    assert np.isclose(np.cos(got), np.cos(yaw_ned)) and np.isclose(np.sin(got), np.sin(yaw_ned))
    q_ned = frames.quat_enu_flu_to_ned_frd(frames.quat_from_yaw(yaw_enu))
    r = frames.quat_to_rotmat(q_ned)
    assert np.isclose(np.arctan2(r[1, 0], r[0, 0]) % (2 * np.pi), yaw_ned % (2 * np.pi))


def test_that_tilt_is_the_angle_of_body_z_from_world_z():
    q = np.array([np.cos(0.25), np.sin(0.25), 0, 0])  # 0.5 rad about x
    assert np.isclose(frames.tilt_rad(q), 0.5)
    assert np.isclose(frames.tilt_rad(frames.quat_enu_flu_to_ned_frd(q)), 0.5)


def test_that_a_zero_quaternion_is_refused():
    with pytest.raises(ValueError, match="cannot normalize"):
        frames.quat_normalize(np.zeros(4))


@given(st.floats(-3.1, 3.1), st.floats(-0.7, 0.7), st.floats(-0.7, 0.7))
def test_that_yaw_of_recovers_the_heading_of_a_tilted_attitude(yaw, roll, pitch):
    q = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat(scalar_first=True)
    assert np.isclose(np.cos(frames.yaw_of(q) - yaw), 1.0, atol=1e-9)
