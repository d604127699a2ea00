"""Projection operator, seed eq. (19), keeping the adaptive estimate θ inside a ball.

With the convex function ``f(θ) = (‖θ‖² − θ_M²) / (2 ε θ_M + ε²)`` (zero on the sphere of radius
θ_M, one on the sphere of radius θ_M + ε), ::

    proj(θ, y) = y − f(θ) (∇f ∇fᵀ / ‖∇f‖²) y    if f(θ) > 0 and yᵀ∇f(θ) > 0
               = y                               otherwise,

and ``∇f ∇fᵀ / ‖∇f‖² = θ θᵀ / ‖θ‖²``. In continuous time ``θ̇ = proj(θ, y)`` keeps ‖θ‖ ≤ θ_M + ε.
A discrete step can overshoot that sphere by O(dt²), so :func:`projected_step` also maps the
result radially back onto it: the bound then holds at every sample, not only in the limit.

The seed prints the denominator as ``2εθ_M² + ε²``. That operator bounds θ too, at
``√((1 + 2ε)θ_M² + ε²)`` where its f reaches 1; the standard one is used so that ε is a margin
in θ's own unit (the printed one adds a cube to a square: its bound changes with the unit of
acceleration). docs/design-notes.md.
"""

from __future__ import annotations

import numpy as np


def proj(theta: np.ndarray, y: np.ndarray, theta_max: float, eps: float) -> np.ndarray:
    """Eq. (19): the update direction ``y`` with its outward part removed near the bound."""
    n2 = float(theta @ theta)
    f = (n2 - theta_max * theta_max) / (2.0 * eps * theta_max + eps * eps)
    if f > 0.0:
        ty = float(theta @ y)
        if ty > 0.0:  # yᵀ∇f > 0 ⇔ θᵀy > 0 (∇f is a positive multiple of θ)
            return y - f * (ty / n2) * theta
    return y


def projected_step(theta: np.ndarray, y: np.ndarray, dt_s: float, theta_max: float,
                   eps: float) -> np.ndarray:
    """One explicit step ``θ + dt·proj(θ, y)``, never outside ‖θ‖ ≤ θ_M + ε."""
    out = theta + dt_s * proj(theta, y, theta_max, eps)
    bound = theta_max + eps
    n = float(np.sqrt(out @ out))
    if n > bound:
        out = out * (bound / n)
    return out
