"""Attitude as a tilt vector and a yaw, the coordinates in which the limits are convex.

A scalar-first unit quaternion ``q`` (body FLU → world ENU) is split into a *swing* about a
horizontal axis and a *twist* about z: ``q = q_swing ⊗ q_twist(ψ)``. The body z axis (the
thrust direction, R e3 of seed eq. 1) depends only on the swing; the tilt of q is the swing
angle. The swing is stored as its rotation vector ``τ = α·u`` (u horizontal, α = tilt), so
"tilt ≤ θ_max" is the disc |τ| ≤ θ_max and a rate limit is a step of bounded length in τ:
moving from a point of the disc toward another one along a straight line never leaves it.

Small quaternion helpers live here rather than in ``mocap/base/frames.py`` because ``safety/``
may import nothing else of ours; they work on plain floats for speed.
"""

from __future__ import annotations

import math

_EPS = 1e-9


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def decompose(w: float, x: float, y: float, z: float,
              yaw_if_undefined: float = 0.0) -> tuple[float, float, float]:
    """Unit quaternion (w, x, y, z) → (τx, τy, ψ): tilt vector (rad) and twist yaw (rad).

    ``q_twist = (w, 0, 0, z)/n``, ``q_swing = q ⊗ q_twist⁻¹ = (n, (xw − yz)/n, (xz + yw)/n, 0)``
    with ``n = √(w² + z²)``. When n ≈ 0 (upside down) the yaw is undefined and
    ``yaw_if_undefined`` is used.
    """
    n = math.sqrt(w * w + z * z)
    s = math.sqrt(x * x + y * y)
    if n < _EPS:
        ux, uy = (x / s, y / s) if s > _EPS else (1.0, 0.0)
        return math.pi * ux, math.pi * uy, wrap_pi(yaw_if_undefined)
    yaw = wrap_pi(2.0 * math.atan2(z, w))
    if s < _EPS:
        return 0.0, 0.0, yaw
    alpha = 2.0 * math.atan2(s, n)
    k = alpha / (s * n)  # swing axis = (xw − yz, xz + yw)/(n·s), a unit vector
    return k * (x * w - y * z), k * (x * z + y * w), yaw


def compose(tx: float, ty: float, yaw: float) -> tuple[float, float, float, float]:
    """(τx, τy, ψ) → unit quaternion ``q_swing(τ) ⊗ q_twist(ψ)``, scalar-first, w ≥ 0."""
    alpha = math.sqrt(tx * tx + ty * ty)
    if alpha < 1e-12:
        a, b, c = 1.0, 0.0, 0.0
    else:
        a = math.cos(0.5 * alpha)
        k = math.sin(0.5 * alpha) / alpha
        b, c = tx * k, ty * k
    e, f = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    w, x, y, z = a * e, b * e + c * f, c * e - b * f, a * f
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    return w, x, y, z


def tilt_of(w: float, x: float, y: float, z: float) -> float:
    """Tilt (rad) of a quaternion of any non-zero norm: angle between body z and world z."""
    nn = w * w + x * x + y * y + z * z
    c = 1.0 - 2.0 * (x * x + y * y) / nn
    return math.acos(min(1.0, max(-1.0, c)))


def tilt_vector_for_thrust_direction(bx: float, by: float, bz: float) -> tuple[float, float]:
    """Tilt vector τ whose swing turns e3 into the direction (bx, by, bz) (need not be unit).

    A swing by α about the horizontal unit axis u maps e3 to (u_y sin α, −u_x sin α, cos α),
    so u = (−b_y, b_x)/|b_xy| and α = atan2(|b_xy|, b_z).
    """
    h = math.sqrt(bx * bx + by * by)
    if h < _EPS:
        return 0.0, 0.0
    alpha = math.atan2(h, bz)
    return -by / h * alpha, bx / h * alpha
