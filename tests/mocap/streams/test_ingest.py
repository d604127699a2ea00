"""Y-up conversion and plausibility rejection where mocap enters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap.base.frames import quat_from_yaw, quat_to_rotmat
from mocap.base.tomlconf import ConfigError, build
from mocap.streams.ingest import (
    PlausibilityCheck,
    PlausibilityConfig,
    yup_quat_to_enu_flu,
    yup_to_enu,
    yup_vec_to_enu,
)
from mocap.streams.schema import PoseMessage
from mocap.streams.tracker import PoseTracker


def _m(t, p=(0.0, 0.0, 1.0), q=(1.0, 0.0, 0.0, 0.0), **kw) -> PoseMessage:
    return PoseMessage(body="f", t_capture_s=t, p_enu_m=p, q_wxyz=q, **kw)


def test_that_y_up_up_becomes_enu_up_and_the_frame_stays_right_handed() -> None:
    assert yup_vec_to_enu((0.0, 2.0, 0.0)) == (0.0, 0.0, 2.0)     # up
    assert yup_vec_to_enu((1.0, 0.0, 0.0)) == (1.0, 0.0, 0.0)     # east stays
    assert yup_vec_to_enu((0.0, 0.0, 1.0)) == (0.0, -1.0, 0.0)    # +z is south
    m = np.array([yup_vec_to_enu(e) for e in np.eye(3)]).T
    assert np.linalg.det(m) == pytest.approx(1.0)


def test_that_a_level_body_stays_level_and_a_y_up_yaw_becomes_an_enu_yaw() -> None:
    assert np.allclose(yup_quat_to_enu_flu((1, 0, 0, 0)), (1, 0, 0, 0))
    # Yaw by +30° in Y-up is a rotation about +y (up): it must be +30° about ENU z.
    a = math.radians(30)
    q_yup = (math.cos(a / 2), 0.0, math.sin(a / 2), 0.0)
    assert np.allclose(yup_quat_to_enu_flu(q_yup), quat_from_yaw(a))


def test_that_converted_attitude_maps_body_vectors_consistently_with_positions() -> None:
    # Rotate a body vector in Y-up and convert, versus convert then rotate: must agree.
    rng = np.random.default_rng(3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    v_body_yup = rng.normal(size=3)
    world_yup = quat_to_rotmat(q) @ v_body_yup
    q_enu = np.asarray(yup_quat_to_enu_flu(tuple(q)))
    assert np.allclose(quat_to_rotmat(q_enu) @ np.asarray(yup_vec_to_enu(tuple(v_body_yup))),
                       yup_vec_to_enu(tuple(world_yup)))


def test_that_yup_to_enu_converts_every_field_of_a_message() -> None:
    m = yup_to_enu(_m(1.0, p=(1.0, 2.0, 3.0), v_enu_m_s=(0.0, 1.0, 0.0)))
    assert m.p_enu_m == (1.0, -3.0, 2.0) and m.v_enu_m_s == (0.0, 0.0, 1.0)


@pytest.mark.parametrize("prev, msg, reason", [
    (None, _m(1.0, occluded=True), "occluded"),
    (None, _m(1.0, quality=0.1), "quality"),
    (None, _m(1.0, q=(math.cos(0.8), math.sin(0.8), 0.0, 0.0)), "tilt"),  # 91.7°
    (_m(1.0), _m(1.01, p=(0.6, 0.0, 1.0)), "step"),
    (_m(1.0), _m(1.01, p=(0.1, 0.0, 1.0)), "speed_xy"),      # 10 m/s
    (_m(1.0), _m(1.01, p=(0.0, 0.0, 1.06)), "speed_z"),      # 6 m/s
    (_m(1.0), _m(1.01, q=tuple(quat_from_yaw(0.3))), "angular_rate"),  # 30 rad/s
])
def test_that_implausible_samples_are_rejected_with_their_reason(prev, msg, reason) -> None:
    check = PlausibilityCheck(PlausibilityConfig(min_quality=0.5))
    assert check(prev, msg) == reason


def test_that_plausible_motion_and_reacquisition_after_a_gap_are_accepted() -> None:
    check = PlausibilityCheck()
    assert check(_m(1.0), _m(1.01, p=(0.05, 0.0, 1.02), q=tuple(quat_from_yaw(0.1)))) is None
    assert check(_m(1.0), _m(2.0, p=(3.0, 0.0, 1.0))) is None  # 1 s gap: 3 m/s, no step bound
    assert check(None, _m(1.0, p=(100.0, 0.0, 1.0))) is None


@pytest.mark.parametrize("gap_s, p, q, reason", [
    (1.0, (20.0, 0.0, 1.0), (1, 0, 0, 0), "speed_xy"),        # 20 m in 1 s
    (0.6, (0.0, 0.0, 5.0), (1, 0, 0, 0), "speed_z"),          # 4 m up in 0.6 s
    (0.6, (0.0, 0.0, 1.0), tuple(quat_from_yaw(3.14)), None),  # 180° in 0.6 s: 5 rad/s
    (0.06, (0.0, 0.0, 1.0), tuple(quat_from_yaw(3.14)), "angular_rate"),
])
def test_that_the_checks_hold_across_a_gap(gap_s, p, q, reason) -> None:
    # Before: past reset_after_s every check was skipped, so any pose was taken after a gap.
    check = PlausibilityCheck()
    assert check(_m(1.0), _m(1.0 + gap_s, p=p, q=q)) == reason


def test_that_a_drag_resuming_after_a_gap_stays_refused_until_reacquired() -> None:
    tr = PoseTracker(ingest=PlausibilityCheck())
    tr.update(_m(1.0, seq=0), 1.0)
    # 0.6 s of silence, then the stream resumes 7.9 m away and keeps going
    for k in range(10):
        t = 1.6 + 0.01 * k
        assert not tr.update(_m(t, p=(7.9 + 0.01 * k, 0.0, 1.0), seq=1 + k), t)
    assert tr.latest("f", 1.7).msg.p_enu_m[0] == 0.0
    assert tr.suspect("f", 1.7) == "jump"


def test_that_the_tracker_counts_rejections_from_the_plausibility_check() -> None:
    tr = PoseTracker(ingest=PlausibilityCheck())
    tr.update(_m(1.0, seq=0), 1.0)
    tr.update(_m(1.01, p=(2.0, 0, 1), seq=1), 1.01)
    tr.update(_m(1.02, occluded=True, seq=2), 1.02)
    tr.update(_m(1.03, p=(0.01, 0, 1), seq=3), 1.03)
    c = tr.counters("f")
    assert c.rejected_by_reason == (("occluded", 1), ("step", 1)) and c.accepted == 2


def test_that_limits_load_from_toml_and_refuse_bad_values() -> None:
    assert build(PlausibilityConfig, {"max_step_m": 0.2}).max_step_m == 0.2
    with pytest.raises(ConfigError, match="max_tilt_deg"):
        build(PlausibilityConfig, {"max_tilt_deg": 200.0}, source="m.toml")
