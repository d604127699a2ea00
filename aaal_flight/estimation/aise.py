"""Adaptive input and state estimation (AISE) of the carrier, seed eqs. (20), (22)–(27).

After Ansari & Bernstein, "Input estimation for nonminimum-phase systems with application to
acceleration estimation for a maneuvering vehicle" (IEEE TCST, 2019) and Verma, Sanjeevini,
Sumer & Bernstein, "Real-time numerical differentiation of sampled data using adaptive input
and state estimation" (IJC, 2023). Per axis (world ENU) the state is ``x = [p, v, a]`` and the
unknown input ``d`` is the carrier jerk. One step, at each measurement ``y_k`` taken ``T``
after the previous one (variable ``T``):

1. forecast, eq. (20) with (22): ``x_fc,k = A(T) x_da,k−1 + B(T) d̂_k−1``,
   ``P_f = A P_da Aᵀ + V1(T)``;
2. innovation ``z_k = C x_fc,k − y_k`` (``C = [1, 0, 0]``);
3. input estimate by a recursive-least-squares-tuned IIR filter of the innovations, eq. (23):
   ``d̂_k = Σ_{i=1..n_e} P_i,k d̂_k−i + Σ_{i=0..n_e} Q_i,k z_k−i = Φ_k θ_k`` with
   ``θ`` of eq. (27). θ minimises the retrospective cost of the filtered regressor
   ``Φ̃_k = G_f(q) Φ_k`` and filtered input ``d̃_k = G_f(q) d̂_k``::

       ẑ_k(θ) = z_k − d̃_k + Φ̃_k θ          (what z_k would have been with θ, eq. 26)
       J_k(θ) = Σ λ^(k−i) [ẑ_i(θ)² + R_d (Φ_i θ)²] + regularisation

   solved recursively (eqs. 24–25) with forgetting λ and the resetting term (1−λ)R_∞::

       P⁻¹ ← λ P⁻¹ + (1−λ) R_∞ + Φ̄ᵀ R̄ Φ̄,   θ ← θ − P Φ̄ᵀ R̄ (z̄ + Φ̄ θ)

   with ``Φ̄ = [Φ̃; Φ]``, ``z̄ = [z − d̃; 0]``, ``R̄ = diag(1, R_d)``. The sign is the one that
   decreases J with our ``z = C x_fc − y`` (the seed's eq. 25 writes ``+`` with the opposite
   sign convention inside P). G_f is the FIR filter of the first ``n_f`` Markov parameters
   ``H_i = C Ā^(i−1) B`` of the map from an input error to the innovations, with the
   estimator's closed loop ``Ā = A (I − K C)`` (Ansari & Bernstein: the FIR captures the
   non-minimum-phase zero of the sampled triple integrator, at ≈ −3.7, which an inverse
   cannot);
4. data assimilation (Kalman correction): ``K = P_f Cᵀ / (C P_f Cᵀ + r)``,
   ``x_da,k = x_fc,k − K z_k``, ``P_da = (I − K C) P_f``.

``V1`` is the covariance of the input-estimation error, modelled as white jerk of spectral
density ``jerk_noise_psd_m2_s5`` (a constant-acceleration KF when the input estimate is off,
``input_estimation = false``). The regression runs in normalised units (innovations in units
of the measurement noise, inputs as the position they move in one nominal step) so that θ is
O(1) at any rate.

Out-of-order measurements are dropped and counted; a duplicate time (``T = 0``) is fused
without propagation and without a regression step (no new sample), so it cannot yield NaN.
The covariance and gain are shared by the axes (same times, same noise); the regression is
per axis. Everything is plain-float code (small sizes: numpy call overhead would dominate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from operator import mul

import numpy as np

from aaal_flight.estimation.types import TargetEstimate, TargetMeasurement
from mocap.base.tomlconf import bounds

AXES = range(3)  # ENU; the covariance and gain are shared, the regression is per axis


@dataclass(frozen=True)
class AISEConfig:
    """AISE parameters. Defaults: camera use (30 Hz, ~5 mm, 50 ms latency).

    For mocap (120–240 Hz, ~1 mm): ``meas_noise_m = 0.001``, ``nominal_rate_hz = 120``
    (see docs/estimation.md for the measured figures of both).
    """

    meas_noise_m: float = field(default=0.005, metadata=bounds(1e-5, 1.0))
    # V1: white-jerk spectral density of the input-estimation error (m²/s⁵).
    jerk_noise_psd_m2_s5: float = field(default=0.1, metadata=bounds(1e-4, 1e6))
    input_estimation: bool = True  # false: d̂ ≡ 0, a constant-acceleration KF
    n_e: int = field(default=1, metadata=bounds(1, 8))  # IIR order of eq. (23)
    n_f: int = field(default=8, metadata=bounds(1, 16))  # FIR length of G_f
    forgetting: float = field(default=0.99, metadata=bounds(0.5, 1.0))  # λ of eq. (24)
    # input weight R_d (normalised units: a 1-σ innovation ≈ 800 m/s³ of one-step jerk at
    # 30 Hz, so R_d = 1 let noise drive d̂ to its clip; 1e4 keeps d̂ physical — docs/estimation.md)
    r_d: float = field(default=1.0e4, metadata=bounds(0.0, 1e8))
    r_inf: float = field(default=1.0, metadata=bounds(1e-9, 1e9))  # R_∞ = r_inf I, and P₀⁻¹
    jerk_max_m_s3: float = field(default=50.0, metadata=bounds(0.1, 1e4))  # |d̂| clip
    nominal_rate_hz: float = field(default=30.0, metadata=bounds(1.0, 2000.0))  # scaling only
    init_vel_std_m_s: float = field(default=2.0, metadata=bounds(1e-3, 100.0))
    init_acc_std_m_s2: float = field(default=5.0, metadata=bounds(1e-3, 100.0))
    converged_acc_std_m_s2: float = field(default=2.0, metadata=bounds(1e-4, 100.0))
    converged_min_updates: int = field(default=30, metadata=bounds(1, 100_000))
    # The controller adds the estimated carrier acceleration as feed-forward when true.
    accel_feedforward: bool = True
def _solve(m: list[list[float]], g: list[float]) -> list[float]:
    """Solve ``m x = g`` for a small symmetric positive-definite ``m`` (Cholesky, floats)."""
    n = len(g)
    if n == 3:  # the default n_e = 1: unrolled, the generic loops cost ~3× more
        (a, b, c), (_, d, e), (_, _, f) = m
        l00 = math.sqrt(a)
        l10, l20 = b / l00, c / l00
        l11 = math.sqrt(d - l10 * l10)
        l21 = (e - l20 * l10) / l11
        l22 = math.sqrt(f - l20 * l20 - l21 * l21)
        y0 = g[0] / l00
        y1 = (g[1] - l10 * y0) / l11
        y2 = (g[2] - l20 * y0 - l21 * y1) / l22
        x2 = y2 / l22
        x1 = (y1 - l21 * x2) / l11
        return [(y0 - l10 * x1 - l20 * x2) / l00, x1, x2]
    lo = [[0.0] * n for _ in range(n)]
    for i in range(n):
        row_i = lo[i]
        for j in range(i + 1):
            row_j = lo[j]
            s = m[i][j]
            for q in range(j):
                s -= row_i[q] * row_j[q]
            row_i[j] = math.sqrt(s) if i == j else s / row_j[j]
    y = [0.0] * n
    for i in range(n):
        s = g[i]
        for q in range(i):
            s -= lo[i][q] * y[q]
        y[i] = s / lo[i][i]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        s = y[i]
        for q in range(i + 1, n):
            s -= lo[q][i] * x[q]
        x[i] = s / lo[i][i]
    return x


def _forecast_covariance(p: list[list[float]], dt: float, q: float
                         ) -> tuple[float, float, float, float, float, float]:
    """``P_f = A(T) P Aᵀ + V1(T)`` (eq. 22), ``V1`` of white jerk of spectral density ``q``;
    the upper triangle (f00, f01, f02, f11, f12, f22). At ``dt = 0`` exactly P."""
    h2 = 0.5 * dt * dt
    r0 = [p[0][j] + dt * p[1][j] + h2 * p[2][j] for j in range(3)]
    r1 = [p[1][j] + dt * p[2][j] for j in range(3)]
    r2 = p[2]
    d3 = dt * dt * dt
    return (r0[0] + dt * r0[1] + h2 * r0[2] + q * d3 * dt * dt / 20.0,
            r0[1] + dt * r0[2] + q * d3 * dt / 8.0,
            r0[2] + q * d3 / 6.0,
            r1[1] + dt * r1[2] + q * d3 / 3.0,
            r1[2] + q * h2,
            r2[2] + q * dt)


def markov_parameters(dt: float, b: tuple[float, float, float], k: tuple[float, float, float],
                      n_f: int) -> list[float]:
    """``H_i = C Ā^(i−1) B``, i = 1..n_f: the response of the innovations to an input error
    through the estimator's closed loop ``Ā = A(T)(I − K C)`` (not the open-loop A: the
    correction feeds each innovation back into the forecast). ``b`` is ``B(T)``, ``k`` the
    Kalman gain."""
    h2 = 0.5 * dt * dt
    ak = (k[0] + dt * k[1] + h2 * k[2], k[1] + dt * k[2], k[2])  # A K: Ā = A − (A K) e1ᵀ
    v0, v1, v2 = b
    h = [0.0] * n_f
    for i in range(n_f):
        h[i] = v0
        v0, v1, v2 = (v0 + dt * v1 + h2 * v2 - ak[0] * v0,
                      v1 + dt * v2 - ak[1] * v0, v2 - ak[2] * v0)
    return h


class AISE:
    """Adaptive input and state estimation (eqs. 20, 22–27); implements ``TargetEstimator``.

    Plain floats throughout: at these sizes (3×3 covariance, l_θ = 2 n_e + 1 regression) a
    numpy version cost ~75 µs per update, this one a fraction of it.
    """

    def __init__(self, cfg: AISEConfig) -> None:
        self.cfg = cfg
        ne, nf = cfg.n_e, cfg.n_f
        self._ne, self._nf = ne, nf
        lt = self._lt = 2 * ne + 1
        self._r = cfg.meas_noise_m**2
        self._q = cfg.jerk_noise_psd_m2_s5
        # Normalisation: z_n = z / σ, u = d h_ref / σ (h_ref = C B at the nominal step).
        self._h_ref = (1.0 / cfg.nominal_rate_hz) ** 3 / 6.0
        self._u_per_d = self._h_ref / cfg.meas_noise_m
        self._u_max = cfg.jerk_max_m_s3 * self._u_per_d
        self._t: float | None = None
        self._x: list[list[float]] = []  # axis × [p, v, a], from the first measurement
        self._p: list[list[float]] = []  # shared covariance, idem
        self._d_hat = [0.0, 0.0, 0.0]  # jerk estimate (m/s³) driving the next forecast
        self._u_hist = [[0.0] * max(ne, nf) for _ in AXES]  # u_{k−1}, u_{k−2}, …
        self._z_hist = [[0.0] * (ne + 1) for _ in AXES]  # z_k, …, z_{k−ne} (normalised)
        self._phi_hist = [[[0.0] * nf for _ in range(lt)] for _ in AXES]  # Φ by entry
        self._theta = [[0.0] * lt for _ in AXES]
        self._p_inv = [[[cfg.r_inf if i == j else 0.0 for j in range(lt)] for i in range(lt)]
                       for _ in AXES]
        self._reset = (1.0 - cfg.forgetting) * cfg.r_inf
        self.n_updates = 0
        self.dropped_out_of_order = 0

    # --- TargetEstimator -------------------------------------------------------------
    def update(self, meas: TargetMeasurement) -> None:
        """One AISE step with the measurement taken at ``meas.t_meas_s``."""
        yv = meas.p_enu_m
        y = (float(yv[0]), float(yv[1]), float(yv[2]))
        t = float(meas.t_meas_s)
        if self._t is None:
            self._t = t
            self._x = [[y[i], 0.0, 0.0] for i in AXES]
            c = self.cfg
            self._p = [[self._r, 0.0, 0.0], [0.0, c.init_vel_std_m_s**2, 0.0],
                       [0.0, 0.0, c.init_acc_std_m_s2**2]]
            self.n_updates = 1
            return
        dt = t - self._t
        if dt < 0.0:
            self.dropped_out_of_order += 1
            return
        # eq. (20) with d̂ held; at a duplicate time (dt = 0) exactly the identity: fuse only
        h2 = 0.5 * dt * dt
        b = (dt * h2 / 3.0, h2, dt)
        x_fc = []
        for i in AXES:
            (x0, x1, x2), d = self._x[i], self._d_hat[i]
            x_fc.append([x0 + dt * x1 + h2 * x2 + b[0] * d, x1 + dt * x2 + b[1] * d,
                         x2 + b[2] * d])
        f00, f01, f02, f11, f12, f22 = _forecast_covariance(self._p, dt, q=self._q)
        s = f00 + self._r
        k = (f00 / s, f01 / s, f02 / s)
        z = [x_fc[i][0] - y[i] for i in AXES]
        if dt > 0.0 and self.cfg.input_estimation:
            self._input_step(z, dt, b, k)
        self._x = [[xf[0] - k[0] * z[i], xf[1] - k[1] * z[i], xf[2] - k[2] * z[i]]
                   for i, xf in enumerate(x_fc)]
        # P = (I − K C) P_f, kept symmetric by construction.
        row0 = (f00, f01, f02)
        n00 = f00 - k[0] * row0[0]
        n01 = f01 - k[0] * row0[1]
        n02 = f02 - k[0] * row0[2]
        n11 = f11 - k[1] * row0[1]
        n12 = f12 - k[1] * row0[2]
        n22 = f22 - k[2] * row0[2]
        self._p = [[n00, n01, n02], [n01, n11, n12], [n02, n12, n22]]
        self._t = t
        self.n_updates += 1

    def estimate(self, t_s: float) -> TargetEstimate | None:
        """State propagated to ``t_s`` with eq. (20) (holding d̂), the filter unchanged."""
        if self._t is None:
            return None
        tau = t_s - self._t
        h2 = 0.5 * tau * tau
        b0, b1 = tau * h2 / 3.0, h2
        p, v, a = [0.0] * 3, [0.0] * 3, [0.0] * 3
        for i in AXES:
            (x0, x1, x2), d = self._x[i], self._d_hat[i]
            p[i] = x0 + tau * x1 + h2 * x2 + b0 * d
            v[i] = x1 + tau * x2 + b1 * d
            a[i] = x2 + tau * d
        return TargetEstimate(t_s=t_s, p_enu_m=np.array(p), v_enu_m_s=np.array(v),
                              a_enu_m_s2=np.array(a))

    def covariance(self, t_s: float) -> np.ndarray | None:
        """The filter's own 3×3 covariance of ``[p, v, a]`` (every axis: same times, same
        noise) propagated to ``t_s`` as the forecast (22) does; its ``[0, 0] + meas_noise_m²``
        is the innovation variance of a measurement taken at ``t_s``. For consistency checks
        (NEES/NIS), and the input-estimation error is modelled by V1 only."""
        if self._t is None:
            return None
        f00, f01, f02, f11, f12, f22 = _forecast_covariance(self._p, t_s - self._t, self._q)
        return np.array([[f00, f01, f02], [f01, f11, f12], [f02, f12, f22]])

    @property
    def converged(self) -> bool:
        return (self.n_updates >= self.cfg.converged_min_updates
                and math.sqrt(max(self._p[2][2], 0.0)) <= self.cfg.converged_acc_std_m_s2)

    # --- internals -----------------------------------------------------------------
    @property
    def jerk_estimate_m_s3(self) -> np.ndarray:
        """Current input estimate d̂ per axis (m/s³)."""
        return np.array(self._d_hat)

    @property
    def theta(self) -> np.ndarray:
        """Current filter coefficients θ per axis, eq. (27) (normalised units)."""
        return np.array(self._theta)

    def _input_step(self, z: list[float], dt: float, b: tuple[float, float, float],
                    k: tuple[float, float, float]) -> None:
        """Eqs. (23)–(27): update θ by RLS on the retrospective cost, then d̂_k = Φ_k θ."""
        ne, nf, lt = self._ne, self._nf, self._lt
        inv_sigma = 1.0 / self.cfg.meas_noise_m
        inv_h_ref = 1.0 / self._h_ref
        h = [hi * inv_h_ref for hi in markov_parameters(dt, b, k, nf)]
        lam, reset, r_d, u_max = self.cfg.forgetting, self._reset, self.cfg.r_d, self._u_max
        for ax in AXES:
            zh = self._z_hist[ax]
            zh.insert(0, z[ax] * inv_sigma)
            zh.pop()
            uh = self._u_hist[ax]
            phi = uh[:ne] + zh  # Φ_k
            cols = self._phi_hist[ax]  # per regressor entry j: its values at k−1, …, k−nf
            phi_f = [sum(map(mul, h, col)) for col in cols]  # Φ̃_k = Σ H_i Φ_{k−i}
            d_f = sum(map(mul, h, uh))  # d̃_k = Σ H_i u_{k−i}
            th = self._theta[ax]
            e1 = zh[0] - d_f + sum(map(mul, phi_f, th))  # ẑ_k(θ_k)
            e2 = sum(map(mul, phi, th))
            pinv = self._p_inv[ax]
            for i in range(lt):
                fi, pi = phi_f[i], r_d * phi[i]
                row_i = pinv[i]
                row = [lam * row_i[j] + fi * phi_f[j] + pi * phi[j] for j in range(lt)]
                row[i] += reset
                pinv[i] = row
            g = [phi_f[j] * e1 + r_d * phi[j] * e2 for j in range(lt)]
            step = _solve(pinv, g)
            for j in range(lt):
                th[j] -= step[j]
            u = sum(map(mul, phi, th))
            u = min(max(u, -u_max), u_max)
            for j in range(lt):
                cols[j].insert(0, phi[j])
                cols[j].pop()
            uh.insert(0, u)
            uh.pop()
            self._d_hat[ax] = u / self._u_per_d
