"""The per-axis velocity loop the compensators sit in, simulated exactly, for their tests.

Per ENU axis ``ė_v = a + a_d`` with ``a`` the delivered acceleration: either the applied
command itself (``tau_s = 0``) or its first-order lag ``ȧ = (u − a)/τ`` (the attitude loop).
The command is the controller's ``u = −σ_M(k_v e_v) − â_d`` (eq. 18 without gravity), clipped
per axis to ``±u_max(t)`` (the tilt limiter); the clip's excess is passed back to the
compensator on the next step, as the controller does. The disturbance is
``a_d = c + A sin(ω t + φ)`` per axis, integrated in closed form, and the plant is integrated
exactly over each step with the command held: the only discretisation is the compensator's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from aaal_flight.core.types import Compensator


@dataclass(frozen=True)
class Disturbance:
    """``a_d(t) = const + amp · sin(omega · t + phase)``, per axis (arrays of 3)."""

    const_m_s2: np.ndarray
    amp_m_s2: np.ndarray
    omega_rad_s: np.ndarray
    phase_rad: np.ndarray

    def value(self, t: float) -> np.ndarray:
        return self.const_m_s2 + self.amp_m_s2 * np.sin(self.omega_rad_s * t + self.phase_rad)

    def integral(self, t0: float, t1: float) -> np.ndarray:
        w = self.omega_rad_s
        return (self.const_m_s2 * (t1 - t0)
                + self.amp_m_s2 / w * (np.cos(w * t0 + self.phase_rad)
                                       - np.cos(w * t1 + self.phase_rad)))


def disturbance(const=0.0, amp=0.0, omega=1.0, phase=0.0) -> Disturbance:
    """Broadcast scalars or 3-sequences to a :class:`Disturbance`."""
    def v(x):
        return np.broadcast_to(np.asarray(x, dtype=float), (3,)).copy()
    return Disturbance(v(const), v(amp), v(omega), v(phase))


@dataclass(frozen=True)
class LoopRun:
    t_s: np.ndarray  # (N,)
    e_v: np.ndarray  # (N, 3) at the sample times
    a_d_hat: np.ndarray  # (N, 3)
    a_d: np.ndarray  # (N, 3)
    saturated: np.ndarray  # (N, 3) bool
    states: list[dict[str, np.ndarray]]  # every ``state_every``-th compensator state

    def window(self, t0: float, t1: float) -> np.ndarray:
        return (self.t_s >= t0) & (self.t_s < t1)

    def rms(self, t0: float, t1: float) -> np.ndarray:
        """RMS of e_v per axis over [t0, t1)."""
        return np.sqrt(np.mean(self.e_v[self.window(t0, t1)] ** 2, axis=0))

    def peak(self, t0: float, t1: float) -> np.ndarray:
        return np.max(np.abs(self.e_v[self.window(t0, t1)]), axis=0)


def simulate(comp: Compensator, dist: Disturbance, t_end_s: float, *, tau_s: float = 0.1,
             dt_s: float = 0.01, k_v_per_s: float = 3.0,
             sigma_m_s2: tuple[float, float, float] = (8.0, 8.0, 6.0),
             u_max: Callable[[float], float] | None = None,
             rng: np.random.Generator | None = None, dt_jitter: float = 0.0,
             state_every: int = 0) -> LoopRun:
    """Run the loop from rest (e_v = 0, a = 0) to ``t_end_s``.

    ``k_v_per_s`` and ``sigma_m_s2`` (per axis) are the controller's γ_v; the defaults are the
    controller's (velocity.k_v_per_s, velocity.sat_m_s2).

    With ``rng`` and ``dt_jitter`` > 0 each step lasts ``dt_s · (1 + U(−j, j))``.
    """
    n_max = int(math.ceil(t_end_s / (dt_s * (1.0 - dt_jitter)))) + 2
    ts = np.empty(n_max)
    es = np.empty((n_max, 3))
    ahs = np.empty((n_max, 3))
    ads = np.empty((n_max, 3))
    sats = np.zeros((n_max, 3), dtype=bool)
    states: list[dict[str, np.ndarray]] = []
    sigma = np.asarray(sigma_m_s2, dtype=float)
    e = np.zeros(3)
    a = np.zeros(3)
    excess = np.zeros(3)
    e_prev = np.zeros(3)
    t = 0.0
    dt_prev = 0.0
    k = 0
    while t < t_end_s and k < n_max:
        if k > 0:
            comp.advance(dt_prev, e_prev, excess)
        a_hat = comp.estimate(e)
        u_wanted = -np.clip(k_v_per_s * e, -sigma, sigma) - a_hat
        if u_max is not None:
            lim = u_max(t)
            u = np.clip(u_wanted, -lim, lim)
        else:
            u = u_wanted
        excess = u - u_wanted
        ts[k] = t
        es[k] = e
        ahs[k] = a_hat
        ads[k] = dist.value(t)
        sats[k] = excess != 0.0
        if state_every and k % state_every == 0:
            states.append(comp.state())
        dt = dt_s if dt_jitter == 0.0 or rng is None else \
            dt_s * (1.0 + rng.uniform(-dt_jitter, dt_jitter))
        d_int = dist.integral(t, t + dt)
        if tau_s > 0.0:
            decay = math.exp(-dt / tau_s)
            e_next = e + u * dt + (a - u) * tau_s * (1.0 - decay) + d_int
            a = u + (a - u) * decay
        else:
            e_next = e + u * dt + d_int
        e_prev = e
        e = e_next
        t += dt
        dt_prev = dt
        k += 1
    return LoopRun(ts[:k], es[:k], ahs[:k], ads[:k], sats[:k], states)
