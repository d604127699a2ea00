"""AISE against its equations written as matrices: eqs. (20), (22)–(27) step by step.

The implementation is unrolled plain-float code (for speed); this reference builds A(T) and
V1(T) from the continuous triple integrator (matrix exponential, Van Loan's integral), the
Markov parameters as C Ā^(i−1) B, and the regression (24)–(25) as matrix algebra, and both
must agree to rounding on an irregular stream (duplicates, out-of-order samples, the clip
active). It catches a wrong coefficient that no end-to-end figure can (docs/testing.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from aaal_flight.core.types import TargetMeasurement
from aaal_flight.estimation.aise import AISE, AISEConfig

F = np.diag([1.0, 1.0], k=1)  # ẋ = F x + e3 d for x = [p, v, a]
E3 = np.array([0.0, 0.0, 1.0])
C = np.array([1.0, 0.0, 0.0])


def _expm_nilpotent(m: np.ndarray) -> np.ndarray:
    """e^m for a nilpotent m (every matrix here is: strictly triangular blocks), exactly the
    finite series Σ mⁿ/n! (scipy's Padé expm costs ~40× more, and this loop runs it 2000×)."""
    out, term = np.eye(len(m)), np.eye(len(m))
    for n in range(1, len(m)):
        term = term @ m / n
        out = out + term
    return out


def _discrete(dt: float, q: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A = e^(F dt), B = ∫ e^(F s) ds e3, V1 = ∫ e^(F s) e3 q e3ᵀ e^(Fᵀ s) ds (Van Loan)."""
    aug = np.zeros((4, 4))
    aug[:3, :3] = F
    aug[:3, 3] = E3
    big = _expm_nilpotent(aug * dt)
    a, b = big[:3, :3], big[:3, 3]
    van = np.zeros((6, 6))
    van[:3, :3] = -F
    van[:3, 3:] = q * np.outer(E3, E3)
    van[3:, 3:] = F.T
    m = _expm_nilpotent(van * dt)
    v1 = m[3:, 3:].T @ m[:3, 3:]
    return a, b, v1


class Reference:
    """The docstring of aaal_flight/estimation/aise.py, one matrix equation per line."""

    def __init__(self, cfg: AISEConfig) -> None:
        self.cfg = cfg
        ne, nf = cfg.n_e, cfg.n_f
        self.lt = 2 * ne + 1
        self.r = cfg.meas_noise_m ** 2
        self.h_ref = (1.0 / cfg.nominal_rate_hz) ** 3 / 6.0  # C B at the nominal step
        self.u_per_d = self.h_ref / cfg.meas_noise_m
        self.t = None
        self.x = np.zeros((3, 3))  # axis × [p, v, a]
        self.p = np.zeros((3, 3))
        self.d_hat = np.zeros(3)
        self.u_hist = np.zeros((3, max(ne, nf)))  # u_{k−1}, …
        self.z_hist = np.zeros((3, ne + 1))  # z_k, …, z_{k−ne}
        self.phi_hist = np.zeros((3, nf, self.lt))  # Φ_{k−1}, …, Φ_{k−nf}
        self.theta = np.zeros((3, self.lt))
        self.p_inv = np.array([cfg.r_inf * np.eye(self.lt)] * 3)
        self.n_updates = 0
        self.dropped = 0

    def update(self, t: float, y: np.ndarray) -> None:
        cfg = self.cfg
        if self.t is None:
            self.t = t
            self.x = np.column_stack([y, np.zeros(3), np.zeros(3)])
            self.p = np.diag([self.r, cfg.init_vel_std_m_s ** 2, cfg.init_acc_std_m_s2 ** 2])
            self.n_updates = 1
            return
        dt = t - self.t
        if dt < 0.0:
            self.dropped += 1
            return
        a, b, v1 = _discrete(dt, cfg.jerk_noise_psd_m2_s5)
        x_fc = self.x @ a.T + np.outer(self.d_hat, b)  # (20)
        p_f = a @ self.p @ a.T + v1  # (22)
        k = p_f @ C / (C @ p_f @ C + self.r)
        z = x_fc @ C - y
        if dt > 0.0 and cfg.input_estimation:
            self._input_step(z, a, b, k)
        self.x = x_fc - np.outer(z, k)
        self.p = (np.eye(3) - np.outer(k, C)) @ p_f
        self.t = t
        self.n_updates += 1

    def _input_step(self, z, a, b, k) -> None:
        cfg = self.cfg
        ne, nf = cfg.n_e, cfg.n_f
        a_bar = a @ (np.eye(3) - np.outer(k, C))
        h = np.array([C @ np.linalg.matrix_power(a_bar, i) @ b for i in range(nf)]) / self.h_ref
        lam, r_d = cfg.forgetting, cfg.r_d
        u_max = cfg.jerk_max_m_s3 * self.u_per_d
        for ax in range(3):
            self.z_hist[ax] = np.r_[z[ax] / cfg.meas_noise_m, self.z_hist[ax][:-1]]
            phi = np.r_[self.u_hist[ax][:ne], self.z_hist[ax]]  # Φ_k
            phi_f = h @ self.phi_hist[ax]  # Φ̃_k = Σ H_i Φ_{k−i}
            d_f = h @ self.u_hist[ax][:nf]  # d̃_k
            th = self.theta[ax]
            z_hat = z[ax] / cfg.meas_noise_m - d_f + phi_f @ th  # (26)
            self.p_inv[ax] = (lam * self.p_inv[ax] + (1.0 - lam) * cfg.r_inf * np.eye(self.lt)
                              + np.outer(phi_f, phi_f) + r_d * np.outer(phi, phi))  # (24)
            grad = phi_f * z_hat + r_d * phi * (phi @ th)
            self.theta[ax] = th - np.linalg.solve(self.p_inv[ax], grad)  # (25)
            u = float(np.clip(phi @ self.theta[ax], -u_max, u_max))  # (23)
            self.phi_hist[ax] = np.vstack([phi, self.phi_hist[ax][:-1]])
            self.u_hist[ax] = np.r_[u, self.u_hist[ax][:-1]]
            self.d_hat[ax] = u / self.u_per_d

    def estimate(self, t: float) -> np.ndarray:
        a, b, _ = _discrete(t - self.t, 0.0)
        return self.x @ a.T + np.outer(self.d_hat, b)

    def covariance(self, t: float) -> np.ndarray:
        a, _, v1 = _discrete(t - self.t, self.cfg.jerk_noise_psd_m2_s5)
        return a @ self.p @ a.T + v1


@pytest.mark.parametrize("kw", [
    {},  # the shipped defaults (n_e = 1: the unrolled solver)
    # d̂ large and clipped, two IIR taps (the generic solver), a short FIR, faster forgetting
    {"r_d": 1.0, "n_e": 2, "n_f": 5, "jerk_max_m_s3": 3.0, "forgetting": 0.95,
     "r_inf": 3.0, "jerk_noise_psd_m2_s5": 2.0, "nominal_rate_hz": 60.0,
     "init_vel_std_m_s": 0.7, "init_acc_std_m_s2": 3.0, "meas_noise_m": 0.002},
])
def test_that_aise_is_its_equations_step_by_step(kw):
    cfg = AISEConfig(**kw)
    est, ref = AISE(cfg), Reference(cfg)
    rng = np.random.default_rng(11)
    t = 3.0
    clipped = False
    for k in range(400):
        t += {0: 0.0, 1: -0.02, 2: 0.07}.get(k % 11, 1 / 30) if k else 0.0
        truth = np.array([np.sin(1.3 * t), 0.2 * t ** 3 % 5.0, 0.5 * np.cos(3.0 * t)])
        y = truth + rng.normal(0.0, cfg.meas_noise_m, 3)
        est.update(TargetMeasurement(t_meas_s=t, p_enu_m=y))
        ref.update(t, y)
        tau = 0.013 * (k % 4)
        e = est.estimate(t + tau)
        np.testing.assert_allclose(np.column_stack([e.p_enu_m, e.v_enu_m_s, e.a_enu_m_s2]),
                                   ref.estimate(t + tau), rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(est.covariance(t + tau), ref.covariance(t + tau),
                                   rtol=1e-7, atol=1e-15)
        np.testing.assert_allclose(est.jerk_estimate_m_s3, ref.d_hat, rtol=1e-6, atol=1e-9)
        clipped |= bool(np.any(np.abs(ref.d_hat) >= cfg.jerk_max_m_s3 * (1 - 1e-12)))
        assert (est.n_updates, est.dropped_out_of_order) == (ref.n_updates, ref.dropped)
    assert np.abs(ref.d_hat).max() > 0.0 or not cfg.input_estimation
    if kw:
        assert clipped  # the clip of d̂ was exercised
