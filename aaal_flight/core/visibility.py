"""Camera-aware acquisition: watch the pad until the estimate is mature, then catch up.

With a body-fixed downward camera, the tilt the follower needs to catch a moving pad rotates
the view away from it (the camera looks back when the follower accelerates forward), so a
standing-start catch-up loses the pad within a frame or two and the estimator dead-reckons
from a handful of images (docs/estimation.md, "What limits the camera rows"). This module
holds the law of docs/control.md §9:

* **Watch phase** (q = 0, from the first measurement until the estimate is mature): the
  follower does *not* track the carrier's velocity. It climbs to ``h_watch_m`` above the pad,
  where the same field of view covers more ground, and follows the pad — or the centre of its
  estimated orbit, ``c = p̂ + â/ω̂²`` for a harmonic motion (``a = −ω² (p − c)``) — only slowly,
  ``u_v⊥ = −σ_{V_w}(k_w (x_f − x_aim)⊥)``, with no compensation and no carrier feed-forward.
* **View limit**: the horizontal part of the commanded acceleration is scaled by the largest
  ``s ∈ [0, 1]`` for which the pad, seen with the attitude that acceleration commands
  (:func:`aaal_flight.core.attitude_planner.plan_attitude`), projects into the image with a
  margin (:func:`pad_pixel`, the camera model of ``mocap/scene/pad.py``). If the pad is out of view
  even level (s = 0), the limit cannot help and s = 1. Always on in the watch phase; in
  synchronization only with ``view_limit_in_sync`` (there the feed-forward is kept whole and
  only the feedback is scaled, as in the tilt limiter).
* **Hand-over**: when the phase ends, the compensator starts from its initial state (it was
  not advanced while watching, so it did not learn the watch manoeuvre as a disturbance) and
  the ordinary synchronization γ_0 (§2) brings the follower down to ``h_sync`` over the pad.

Pure: the time is an argument (the first measurement time comes from the controller).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from aaal_flight.core.attitude_planner import VehicleModel, plan_attitude
from mocap.base.frames import quat_to_rotmat
from mocap.base.tomlconf import bounds, positive
from mocap.scene.pad import CameraModel


@dataclass(frozen=True)
class AcquisitionConfig:
    """``[controller.acquisition]``: the watch phase and the view limit (docs/control.md §9).

    Off by default: ideal and mocap sensing have no field of view, and the defaults keep
    their figures.
    """

    enabled: bool = False
    watch_min_s: float = field(default=1.5, metadata=bounds(0.0, 30.0))
    watch_max_s: float = field(default=4.0, metadata=bounds(0.0, 60.0))
    # the phase ends after watch_min_s only once the estimator reports convergence
    require_converged: bool = True
    h_watch_m: float = field(default=2.5, metadata=bounds(0.2, 10.0))
    w_watch_max_m_s: float = field(default=2.0, metadata=positive())
    k_watch_per_s: float = field(default=1.0, metadata=positive())
    v_watch_max_m_s: float = field(default=1.0, metadata=positive())
    # what the slow planar pursuit aims at: the pad, or the centre of its estimated orbit
    # (needs an estimator with ω̂: kind "harmonic"; falls back to the pad while ω̂ is small)
    aim: Literal["pad", "orbit_centre"] = "pad"
    omega_min_rad_s: float = field(default=0.3, metadata=positive())
    view_margin_px: float = field(default=30.0, metadata=bounds(0.0, 1000.0))
    # the pad is predicted this far ahead (≈ the attitude time constant) for the view test
    view_lead_s: float = field(default=0.1, metadata=bounds(0.0, 1.0))
    view_limit_in_sync: bool = False
    # heading turned so the horizontal acceleration (the tilt) lies along the body y axis, the
    # image's wide (65°) axis, at most yaw_rate_max_rad_s (PX4's MC_YAWRATE_MAX is 200°/s);
    # only while the horizontal acceleration exceeds yaw_align_min_accel_m_s2
    yaw_align: bool = False
    yaw_rate_max_rad_s: float = field(default=3.0, metadata=bounds(0.1, 10.0))
    yaw_align_min_accel_m_s2: float = field(default=1.0, metadata=bounds(0.0, 20.0))
    camera: CameraModel = field(default_factory=CameraModel)


def pad_pixel(r_pad_world_m: np.ndarray, r_body_world: np.ndarray, cam: CameraModel
              ) -> tuple[float, float] | None:
    """Pixel ``(u, v)`` of a point at ``r_pad_world_m`` from the body centre (world ENU), seen
    by ``cam`` on a body with attitude ``r_body_world`` (body→world); None behind the camera.
    Pinhole without distortion (the margin covers it)."""
    r_cam = cam.r_body_cam.T @ (r_body_world.T @ r_pad_world_m - cam.t_body_cam)
    z = float(r_cam[2])
    if z <= 1e-6:
        return None
    return (cam.fx_px * float(r_cam[0]) / z + cam.cx_px,
            cam.fy_px * float(r_cam[1]) / z + cam.cy_px)


def in_view(r_pad_world_m: np.ndarray, r_body_world: np.ndarray, cam: CameraModel,
            margin_px: float) -> bool:
    px = pad_pixel(r_pad_world_m, r_body_world, cam)
    if px is None:
        return False
    u, v = px
    return (margin_px <= u <= cam.width_px - 1 - margin_px
            and margin_px <= v <= cam.height_px - 1 - margin_px)


def _attitude(u_a: np.ndarray, yaw_rad: float, vm: VehicleModel) -> np.ndarray:
    q_wxyz, _, _ = plan_attitude(u_a, yaw_rad, vm)
    return quat_to_rotmat(q_wxyz)


def view_scale(u_keep: np.ndarray, u_scaled: np.ndarray, r_pad_world_m: np.ndarray,
               yaw_rad: float, vm: VehicleModel, cam: CameraModel, margin_px: float,
               iterations: int = 12, scale_vertical: bool = False) -> float:
    """Largest ``s ∈ [0, 1]`` with the pad in view under the attitude commanded by
    ``u_keep + s·u_scaled`` (the horizontal part of ``u_scaled`` only, its vertical part kept
    whole; with ``scale_vertical`` all of it). 1 when the pad is in view anyway or out of view
    even at s = 0."""
    us = np.array(u_scaled, dtype=float)
    base = np.array(u_keep, dtype=float)
    if not scale_vertical:
        base[2] += float(us[2])
        us[2] = 0.0

    def ok(s: float) -> bool:
        return in_view(r_pad_world_m, _attitude(base + s * us, yaw_rad, vm), cam, margin_px)

    if ok(1.0) or not ok(0.0):
        return 1.0
    lo, hi = 0.0, 1.0  # ok(lo), not ok(hi)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def orbit_centre(p_m: np.ndarray, a_m_s2: np.ndarray, omega_rad_s: float) -> np.ndarray:
    """Centre of a harmonic motion from its state: ``a = −ω² (p − c)`` ⇒ ``c = p + a/ω²``
    (horizontal only; the vertical stays the pad's)."""
    c = np.array(p_m, dtype=float)
    w2 = omega_rad_s * omega_rad_s
    c[:2] += np.asarray(a_m_s2, dtype=float)[:2] / w2
    return c


def watch_reference(p_f: np.ndarray, v_f: np.ndarray, p_t: np.ndarray, v_t: np.ndarray,
                    p_aim: np.ndarray, v_aim: np.ndarray, cfg: AcquisitionConfig,
                    k_z_per_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity reference of the watch phase and its time derivative along the motion.

    ``u_v = (−σ_{V_w}(k_w (p_f − p_aim)⊥), v_t3 − σ_{W_w}(k_z (e_p3 − h_watch)))``; the second
    return is its derivative along the motion, ``−D (v_f − v_aim)`` (the aim point moves with
    ``v_aim``: the pad's velocity, or zero for an orbit centre), the counterpart of the term
    ``−D_ep γ (e_v − γ)`` of eq. 18 for this reference.
    """
    ex, ey = float(p_f[0] - p_aim[0]), float(p_f[1] - p_aim[1])
    rho = math.hypot(ex, ey)
    k, vmax = cfg.k_watch_per_s, cfg.v_watch_max_m_s
    if k * rho <= vmax:
        gx, gy = k * ex, k * ey
        jh = np.array([[k, 0.0], [0.0, k]])
    else:
        c = vmax / rho
        ux, uy = ex / rho, ey / rho
        gx, gy = c * ex, c * ey
        jh = c * np.array([[1.0 - ux * ux, -ux * uy], [-ux * uy, 1.0 - uy * uy]])
    ez = float(p_f[2] - p_t[2]) - cfg.h_watch_m
    gz = k_z_per_s * ez
    dz = k_z_per_s
    if abs(gz) > cfg.w_watch_max_m_s:
        gz, dz = math.copysign(cfg.w_watch_max_m_s, gz), 0.0
    u_v = np.array([-gx, -gy, float(v_t[2]) - gz])
    du = np.zeros(3)
    du[:2] = -(jh @ (np.asarray(v_f[:2], dtype=float) - np.asarray(v_aim[:2], dtype=float)))
    du[2] = -dz * float(v_f[2] - v_t[2])
    return u_v, du


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def wide_axis_yaw(yaw_rad: float, u_a: np.ndarray, dt_s: float, cfg: AcquisitionConfig
                  ) -> float:
    """Next heading: towards the nearer of the two headings that put the horizontal part of
    ``u_a`` along the body ±y axis (the tilt about the body x axis: the image's wide axis,
    since the image top is towards the nose), rate-limited; unchanged below the threshold."""
    ux, uy = float(u_a[0]), float(u_a[1])
    if math.hypot(ux, uy) < cfg.yaw_align_min_accel_m_s2 or dt_s <= 0.0:
        return yaw_rad
    d = _wrap(math.atan2(uy, ux) - math.pi / 2.0 - yaw_rad)
    if abs(d) > math.pi / 2.0:
        d = _wrap(d + math.pi)
    step = cfg.yaw_rate_max_rad_s * dt_s
    return _wrap(yaw_rad + min(max(d, -step), step))
