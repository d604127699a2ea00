"""The brake the supervisor flies instead of the controller: its thrust vector is the one the
velocity law asks for (seed eq. 1 with u_a = a + g e3), within the fallback's tilt."""

from __future__ import annotations

import math

import numpy as np

from mocap.base.frames import quat_to_rotmat
from safety.attitude import compose
from safety.fallback import G_M_S2, brake


def _thrust_accel(sp, hover: float) -> np.ndarray:
    """The acceleration the setpoint's thrust gives (world ENU, m/s²), hover thrust ↔ g."""
    r = quat_to_rotmat(np.array(compose(sp.tx, sp.ty, sp.yaw)))
    return sp.thrust / hover * G_M_S2 * r[:, 2]


def test_that_the_brake_thrust_is_the_velocity_law_within_the_tilt_cap():
    rng = np.random.default_rng(8)
    capped = free = 0
    for _ in range(300):
        v = rng.normal(0.0, 2.0, 3)
        vz_ref, k_v = rng.uniform(-1.0, 0.0), rng.uniform(0.5, 3.0)
        tilt_max, hover, yaw = rng.uniform(0.2, 0.6), rng.uniform(0.3, 0.7), rng.uniform(-3, 3)
        sp = brake(*v, vz_ref_m_s=vz_ref, k_v_per_s=k_v, tilt_max_rad=tilt_max,
                   hover_thrust_norm=hover, yaw_rad=yaw)
        a = np.array([-k_v * v[0], -k_v * v[1],
                      np.clip(-k_v * (v[2] - vz_ref), -G_M_S2 / 2, G_M_S2 / 2)])
        want = a + [0.0, 0.0, G_M_S2]  # u_a = a + g e3
        got = _thrust_accel(sp, hover)
        assert sp.yaw == yaw
        if math.atan2(math.hypot(want[0], want[1]), want[2]) <= tilt_max:
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
            free += 1
        else:  # tilted as far as allowed toward the wanted direction, vertical part kept
            assert math.isclose(math.atan2(math.hypot(got[0], got[1]), got[2]), tilt_max,
                                rel_tol=1e-9)
            assert math.isclose(got[2], want[2], rel_tol=1e-9)
            cross = got[0] * want[1] - got[1] * want[0]
            assert abs(cross) <= 1e-9 * np.linalg.norm(want) ** 2 and got[:2] @ want[:2] > 0
            capped += 1
    assert capped > 50 and free > 50


def test_that_an_unknown_velocity_gives_a_level_hover():
    for v in [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf)]:
        sp = brake(*v, vz_ref_m_s=-0.5, k_v_per_s=1.5, tilt_max_rad=0.3,
                   hover_thrust_norm=0.45, yaw_rad=0.25)
        assert (sp.tx, sp.ty, sp.yaw, sp.thrust) == (0.0, 0.0, 0.25, 0.45)
