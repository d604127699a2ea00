"""The fence hold's release check: would the controller's command, flown for the lookahead,
end in a fence conflict? Checked against the physics written out independently."""

from __future__ import annotations

import dataclasses

import numpy as np

from mocap.base.frames import quat_to_rotmat
from safety import geofence
from safety.config import FenceConfig, SafetyConfig
from safety.supervisor import Supervisor
from tests.safety.helpers import healthy

G = 9.81


def _expected(cfg: SafetyConfig, p, v, q_wxyz, thrust) -> bool:
    """a = thrust/hover·g·R e3 − g e3 held for the lookahead T, then the hold law's stop point
    from p + vT + aT²/2 with v + aT: a conflict when it is not inside by the margin."""
    a = thrust / cfg.limits.hover_thrust_norm * G * quat_to_rotmat(q_wxyz)[:, 2]
    a[2] -= G
    t = cfg.fence.lookahead_s
    p1, v1 = p + v * t + 0.5 * a * t * t, v + a * t
    stop = geofence.predicted_point(cfg.fence, *p1, *v1, k_v_per_s=cfg.fallback.hold_k_v_per_s)
    return not geofence.inside_m(cfg.fence, *stop, floor=False) >= cfg.fence.margin_m


def test_that_the_release_check_flies_the_command_for_the_lookahead():
    cfg = SafetyConfig(fence=FenceConfig(x_min_m=-2.0, x_max_m=3.0, y_min_m=-3.0,
                                         y_max_m=1.5, ceiling_m=3.0, lookahead_s=0.4))
    sup = Supervisor(cfg)
    rng = np.random.default_rng(4)
    verdicts = []
    for _ in range(400):
        p = rng.uniform([-1.6, -2.6, 0.5], [2.6, 1.1, 2.5])
        v = rng.normal(0.0, 0.5, 3)
        q = rng.normal(size=4)
        q[1:] *= rng.uniform(0.0, 0.25)  # mostly moderate tilts, some steep
        q /= np.linalg.norm(q)
        thrust = rng.uniform(0.3, 0.7)
        inp = dataclasses.replace(healthy(1.0), cmd_q_wxyz=q, cmd_thrust_norm=thrust)
        got = sup._release_would_breach(inp, *p, *v)
        assert got == _expected(cfg, p, v, q, thrust), (p, v, q, thrust)
        verdicts.append(got)
    assert 0.2 < np.mean(verdicts) < 0.8  # both answers are exercised


def test_that_a_garbage_command_is_never_released():
    sup = Supervisor(SafetyConfig())
    for q, thrust in [(np.array([np.nan, 0.0, 0.0, 0.0]), 0.5), (np.zeros(4), 0.5),
                      (np.array([1.0, 0.0, 0.0, 0.0]), np.nan),
                      (np.array([1.0, 0.0, 0.0, 0.0]), np.inf)]:
        inp = dataclasses.replace(healthy(1.0), cmd_q_wxyz=q, cmd_thrust_norm=thrust)
        assert sup._release_would_breach(inp, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0)
    level = dataclasses.replace(healthy(1.0), cmd_thrust_norm=0.5)  # hover at the centre
    assert not sup._release_would_breach(level, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0)
