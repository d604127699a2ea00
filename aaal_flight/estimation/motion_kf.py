"""Delay-compensated carrier KF with a target motion model beyond constant velocity (issue 10).

Per axis (world ENU) the state is ``x = [p, v, a]``. Two motion models, both driven by white
jerk of spectral density ``q`` (``jerk_noise_psd_m2_s5``):

* ``ca`` — constant acceleration: ``ȧ = w``, the transition of eq. (20)/(22) with the jerk
  input zero (the "CA-KF" of docs/estimation.md);
* ``harmonic`` — a Singer-like manoeuvre model for periodic targets, ``ȧ = −ω² v + w``: the
  velocity and acceleration rotate at ω (a circle, a heave or a figure-eight axis at its own
  rate satisfies it exactly). Exact discretisation over ``T``::

      A(T) = [[1, sin(ωT)/ω, (1 − cos ωT)/ω²], [0, cos ωT, sin(ωT)/ω], [0, −ω sin ωT, cos ωT]]

  which tends to the CA transition as ω → 0. ω is *estimated*: ω̂² is the ratio of the
  exponentially averaged ‖a‖² and ‖v‖² of the estimate (for a harmonic motion at ω,
  ‖a‖ = ω‖v‖ on average), averaged with time constant ``omega_tau_s``, clipped to
  ``[0, omega_max_rad_s]``, and relaxed to 0 (the CA model) while the carrier is slower than
  ``omega_min_speed_m_s``. One ω for all axes, so the covariance and gain are shared.
  The process noise is the white-jerk ``Q(T)`` of the CA model (exact for ω = 0, accurate
  for ωT ≪ 1: 30 Hz and ω ≤ 4 rad/s gives ωT ≤ 0.13).

Time handling (issue 10):

* every measurement is fused at the time it was **taken** (``t_meas_s``);
* a measurement taken before the last one fused (out of sequence) is **re-propagated**: the
  filter returns to its saved state just before the late measurement's time and fuses the
  buffered measurements again in time order. The buffer holds the measurements of the last
  ``buffer_s``; older late ones are dropped and counted (``dropped_out_of_order``);
* ``estimate(t_now)`` predicts to ``t_now`` with the model; the velocity and acceleration are
  predicted a further ``lead_s`` ahead (the actuation delay: the attitude loop takes about its
  time constant to realise a command, so the feed-forward should be the carrier's at the
  moment the command acts). The position stays at ``t_now``: the follower's own position is
  "now", and e_p (eq. 4) must compare the two at the same time.

Plain-float code (small sizes: numpy call overhead would dominate).
"""

from __future__ import annotations

import math
from bisect import bisect_right, insort
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from aaal_flight.estimation.types import TargetEstimate, TargetMeasurement
from mocap.base.tomlconf import bounds

_OMEGA_SMALL = 1e-4  # below this ωT the series forms of A(T) are used (no 0/0)


@dataclass(frozen=True)
class MotionKFConfig:
    """Parameters of the CA / harmonic KF. Defaults: camera use (30 Hz, ~5 mm, 50 ms latency).

    ``model`` is set by the estimator kind (``ca`` or ``harmonic``) in the controller config.
    """

    model: Literal["ca", "harmonic"] = "ca"
    meas_noise_m: float = field(default=0.005, metadata=bounds(1e-5, 1.0))
    # The camera's depth is noisier than its lateral position: the vertical axis has its own
    # noise (and so its own covariance and gain).
    meas_noise_vertical_m: float = field(default=0.02, metadata=bounds(1e-5, 1.0))
    # White-jerk spectral density: larger = less lag on manoeuvres, noisier v and a.
    jerk_noise_psd_m2_s5: float = field(default=0.5, metadata=bounds(1e-5, 1e6))
    # ``ca``: Singer manoeuvre time constant of the acceleration (ȧ = −a/τ + w), so that an
    # extrapolation through a gap in the measurements does not grow quadratically; ≥ 1e3 is
    # a pure constant-acceleration model.
    accel_tau_s: float = field(default=1.0, metadata=bounds(0.01, 1e9))
    # v and a predicted this far beyond the asked time: the actuation delay (attitude τ).
    lead_s: float = field(default=0.0, metadata=bounds(0.0, 0.5))
    # Late (out-of-sequence) measurements up to this old are re-propagated, older dropped.
    buffer_s: float = field(default=0.5, metadata=bounds(0.0, 5.0))
    omega_max_rad_s: float = field(default=4.0, metadata=bounds(0.0, 20.0))
    omega_tau_s: float = field(default=1.0, metadata=bounds(0.01, 100.0))
    omega_min_speed_m_s: float = field(default=0.1, metadata=bounds(0.0, 10.0))
    # Fast start of ω̂ (camera acquisition, docs/control.md §9): while the filter is younger
    # than omega_tau_s, average ‖a‖², ‖v‖² over all the updates so far (a growing memory,
    # not a 1 s exponential one started at zero) and take ω̂² from their ratio directly, so ω̂
    # is usable after the few tenths of a second a standing-start camera sees the pad.
    omega_fast_start: bool = False
    # ... and, with it, a batch fit (fit_harmonic: ω = ‖a‖/‖v‖ of a quadratic fitted to the
    # buffered x, y measurements) once at least omega_fit_min_updates are in: the recursive
    # ω̂ needs the filter's acceleration, which a white-jerk KF builds up only over a second;
    # the fit sees the curvature of the first few tenths of a second directly. The fitted ω
    # and planar state replace the filter's while it is young.
    omega_fit_min_updates: int = field(default=4, metadata=bounds(4, 1000))
    init_vel_std_m_s: float = field(default=2.0, metadata=bounds(1e-3, 100.0))
    init_acc_std_m_s2: float = field(default=5.0, metadata=bounds(1e-3, 100.0))
    converged_vel_std_m_s: float = field(default=0.5, metadata=bounds(1e-4, 10.0))
    converged_min_updates: int = field(default=5, metadata=bounds(1, 100_000))


def transition(dt: float, omega: float, alpha: float
               ) -> tuple[float, float, float, float, float, float]:
    """Entries ``(a01, a02, a11, a12, a21, a22)`` of A(T) (a00 = 1, a10 = a20 = 0).

    ``omega > 0``: the harmonic model (ȧ = −ω² v); else the Singer model ȧ = −α a
    (``alpha = 0``: constant acceleration).
    """
    if omega > 0.0:
        wt = omega * dt
        if abs(wt) < _OMEGA_SMALL:
            w2 = omega * omega
            return (dt - w2 * dt**3 / 6.0, 0.5 * dt * dt - w2 * dt**4 / 24.0,
                    1.0 - 0.5 * wt * wt, dt - w2 * dt**3 / 6.0, -w2 * dt, 1.0 - 0.5 * wt * wt)
        sn, c = math.sin(wt), math.cos(wt)
        return sn / omega, (1.0 - c) / (omega * omega), c, sn / omega, -omega * sn, c
    at = alpha * dt
    if abs(at) < _OMEGA_SMALL:
        return dt, 0.5 * dt * dt - alpha * dt**3 / 6.0, 1.0, dt - 0.5 * alpha * dt * dt, 0.0, \
            1.0 - at
    e = math.exp(-at)
    return dt, (at - 1.0 + e) / (alpha * alpha), 1.0, (1.0 - e) / alpha, 0.0, e


def _predict_cov(p: tuple[float, ...], a: tuple[float, ...], q: float, dt: float
                 ) -> tuple[float, float, float, float, float, float]:
    """``A P Aᵀ + Q(dt)`` (white-jerk Q) for ``p = (p00, p01, p02, p11, p12, p22)``."""
    p00, p01, p02, p11, p12, p22 = p
    a01, a02, a11, a12, a21, a22 = a
    r00 = p00 + a01 * p01 + a02 * p02
    r01 = p01 + a01 * p11 + a02 * p12
    r02 = p02 + a01 * p12 + a02 * p22
    r11 = a11 * p11 + a12 * p12
    r12 = a11 * p12 + a12 * p22
    r21 = a21 * p11 + a22 * p12
    r22 = a21 * p12 + a22 * p22
    d2 = dt * dt
    d3 = d2 * dt
    return (r00 + a01 * r01 + a02 * r02 + q * d3 * d2 / 20.0,
            a11 * r01 + a12 * r02 + q * d3 * dt / 8.0,
            a21 * r01 + a22 * r02 + q * d3 / 6.0,
            a11 * r11 + a12 * r12 + q * d3 / 3.0,
            a21 * r11 + a22 * r12 + q * d2 / 2.0,
            a21 * r21 + a22 * r22 + q * dt)


@dataclass
class _Snap:
    """The filter after fusing the measurement taken at ``t``."""

    t: float
    x: list[list[float]]
    ph: tuple[float, ...]  # horizontal covariance (x, y): p00, p01, p02, p11, p12, p22
    pz: tuple[float, ...]  # vertical covariance
    w2: float  # ω̂²
    ea: float  # averaged ‖a‖²
    ev: float  # averaged ‖v‖²
    n: int
    t0: float = 0.0  # time of the first measurement fused


class MotionKF:
    """CA / harmonic KF with re-propagation and a lead; implements ``TargetEstimator``."""

    def __init__(self, cfg: MotionKFConfig) -> None:
        self.cfg = cfg
        self._r = cfg.meas_noise_m**2
        self._rz = cfg.meas_noise_vertical_m**2
        self._alpha = 0.0 if cfg.accel_tau_s >= 1e3 else 1.0 / cfg.accel_tau_s
        self._harmonic = cfg.model == "harmonic"
        self._w_max2 = cfg.omega_max_rad_s**2
        self._s: _Snap | None = None
        self._hist: deque[tuple[_Snap, TargetMeasurement]] = deque()
        # fast start: the (t, x, y) of the first omega_tau_s, in time order, for the fit
        self._young: list[tuple[float, float, float]] = []
        self.dropped_out_of_order = 0
        self.replays = 0

    # --- TargetEstimator -------------------------------------------------------------
    def update(self, meas: TargetMeasurement) -> None:
        """Fuse the measurement taken at ``meas.t_meas_s`` (re-propagating if it is late)."""
        t = float(meas.t_meas_s)
        s = self._s
        if s is None:
            self._s = self._first(meas)
            self._hist.append((self._s, meas))
            if self._harmonic and self.cfg.omega_fast_start:
                self._keep_young(meas)
            return
        if t >= s.t:
            self._s = self._fuse(s, meas)
            self._push(meas)
            if self._harmonic and self.cfg.omega_fast_start:
                self._keep_young(meas)
                self._fit_start()
            return
        hist = self._hist
        if not hist or t < hist[0][0].t or t < s.t - self.cfg.buffer_s:
            self.dropped_out_of_order += 1
            return
        # Re-propagate: back to the last state taken at or before t, then forward again.
        times = [h[0].t for h in hist]
        i = bisect_right(times, t) - 1
        later = [h[1] for h in list(hist)[i + 1:]]
        for _ in range(len(hist) - i - 1):
            hist.pop()
        self._s = hist[-1][0]
        self.replays += 1
        if self._harmonic and self.cfg.omega_fast_start:
            self._keep_young(meas)
        for m in [meas, *later]:
            self._s = self._fuse(self._s, m)
            self._push(m)
            if self._harmonic and self.cfg.omega_fast_start:
                self._fit_start()  # as in order, so a replay still equals the in-order run

    def estimate(self, t_s: float) -> TargetEstimate | None:
        """p at ``t_s``; v and a at ``t_s + lead_s`` (model prediction, filter unchanged)."""
        s = self._s
        if s is None:
            return None
        w = math.sqrt(s.w2)
        a01, a02, _, _, _, _ = transition(t_s - s.t, w, self._alpha)
        _, _, b11, b12, b21, b22 = transition(t_s + self.cfg.lead_s - s.t, w, self._alpha)
        p, v, a = [0.0] * 3, [0.0] * 3, [0.0] * 3
        for i, (x0, x1, x2) in enumerate(s.x):
            p[i] = x0 + a01 * x1 + a02 * x2
            v[i] = b11 * x1 + b12 * x2
            a[i] = b21 * x1 + b22 * x2
        return TargetEstimate(t_s=t_s, p_enu_m=np.array(p), v_enu_m_s=np.array(v),
                              a_enu_m_s2=np.array(a))

    @property
    def converged(self) -> bool:
        s = self._s
        return (s is not None and s.n >= self.cfg.converged_min_updates
                and math.sqrt(max(s.ph[3], 0.0)) <= self.cfg.converged_vel_std_m_s)

    # --- introspection ---------------------------------------------------------------
    @property
    def omega_rad_s(self) -> float:
        """Current ω̂ of the harmonic model (0 for ``ca``)."""
        return 0.0 if self._s is None else math.sqrt(self._s.w2)

    # --- internals -------------------------------------------------------------------
    def _first(self, meas: TargetMeasurement) -> _Snap:
        y = meas.p_enu_m
        c = self.cfg
        return _Snap(float(meas.t_meas_s), [[float(y[i]), 0.0, 0.0] for i in range(3)],
                     (self._r, 0.0, 0.0, c.init_vel_std_m_s**2, 0.0, c.init_acc_std_m_s2**2),
                     (self._rz, 0.0, 0.0, c.init_vel_std_m_s**2, 0.0, c.init_acc_std_m_s2**2),
                     0.0, 0.0, 0.0, 1, float(meas.t_meas_s))

    def _keep_young(self, meas: TargetMeasurement) -> None:
        s = self._s
        t = float(meas.t_meas_s)
        if s is not None and t - s.t0 < self.cfg.omega_tau_s:
            insort(self._young, (t, float(meas.p_enu_m[0]), float(meas.p_enu_m[1])))

    def _fit_start(self) -> None:
        """Fast start: replace ω̂ and the horizontal state by the batch harmonic fit.

        The window is every measurement of the first ``omega_tau_s`` up to the state's time,
        kept in time order: the same set whatever order they arrived in, so a replay gives
        the in-order result."""
        s, c = self._s, self.cfg
        assert s is not None
        if s.n < c.omega_fit_min_updates or s.t - s.t0 >= c.omega_tau_s:
            return
        win = [m for m in self._young if m[0] <= s.t]
        if len(win) < c.omega_fit_min_updates:
            return
        ts = np.array([m[0] for m in win], dtype=float) - s.t
        xy = np.array([(m[1], m[2]) for m in win], dtype=float)
        fit = fit_harmonic(ts, xy, c.omega_max_rad_s)
        if fit is None:
            return
        w, states = fit
        x = [list(v) for v in s.x]
        for i in (0, 1):
            x[i] = list(states[i])
        ev = sum(v[1] * v[1] for v in x)
        if ev <= c.omega_min_speed_m_s**2:
            return
        self._s = _Snap(s.t, x, s.ph, s.pz, w * w, w * w * ev, ev, s.n, s.t0)
        self._hist[-1] = (self._s, self._hist[-1][1])

    def _push(self, meas: TargetMeasurement) -> None:
        hist = self._hist
        assert self._s is not None
        hist.append((self._s, meas))
        horizon = self._s.t - self.cfg.buffer_s
        # keep one state older than the horizon: the base a replay restarts from
        while len(hist) > 1 and hist[1][0].t < horizon:
            hist.popleft()

    def _fuse(self, s: _Snap, meas: TargetMeasurement) -> _Snap:
        t = float(meas.t_meas_s)
        dt = t - s.t
        if dt > 0.0:
            a = transition(dt, math.sqrt(s.w2), self._alpha)
            a01, a02, a11, a12, a21, a22 = a
            q = self.cfg.jerk_noise_psd_m2_s5
            fh = _predict_cov(s.ph, a, q, dt)
            fz = _predict_cov(s.pz, a, q, dt)
            xf = [[x0 + a01 * x1 + a02 * x2, a11 * x1 + a12 * x2, a21 * x1 + a22 * x2]
                  for x0, x1, x2 in s.x]
        else:  # duplicate time: fuse without propagation
            fh, fz = s.ph, s.pz
            xf = [list(x) for x in s.x]
        y = meas.p_enu_m
        x_new = []
        covs = []
        for f, r in ((fh, self._r), (fz, self._rz)):
            f00, f01, f02, f11, f12, f22 = f
            sv = f00 + r
            k0, k1, k2 = f00 / sv, f01 / sv, f02 / sv
            covs.append((f00 - k0 * f00, f01 - k0 * f01, f02 - k0 * f02,
                         f11 - k1 * f01, f12 - k1 * f02, f22 - k2 * f02))
            for i in ((0, 1) if r is self._r else (2,)):
                x0, x1, x2 = xf[i]
                innov = float(y[i]) - x0
                x_new.append([x0 + k0 * innov, x1 + k1 * innov, x2 + k2 * innov])
        w2, ea, ev = s.w2, s.ea, s.ev
        if self._harmonic and dt > 0.0:
            # ω̂² = ⟨‖a‖²⟩ / ⟨‖v‖²⟩, exponentially averaged over omega_tau_s
            g = 1.0 - math.exp(-dt / self.cfg.omega_tau_s)
            young = self.cfg.omega_fast_start and t - s.t0 < self.cfg.omega_tau_s
            if young:
                # growing memory: equal weights on every update since the first
                g = max(g, 1.0 / s.n)
            ea += g * (sum(x[2] * x[2] for x in x_new) - ea)
            ev += g * (sum(x[1] * x[1] for x in x_new) - ev)
            vmin2 = self.cfg.omega_min_speed_m_s**2
            target = min(ea / ev, self._w_max2) if ev > vmin2 else 0.0
            w2 = target if young else w2 + g * (target - w2)
        return _Snap(t, x_new, covs[0], covs[1], w2, ea, ev, s.n + 1, s.t0)



def fit_harmonic(ts: np.ndarray, xy: np.ndarray, omega_max_rad_s: float
                 ) -> tuple[float, list[tuple[float, float, float]]] | None:
    """ω and the planar state at τ = 0 (the newest sample) from a short window of samples.

    A quadratic ``p = p_m + v τ' + ½ a τ'²`` (τ' from the window's mean time; with ≥ 12
    samples also a cubic term) is fitted per axis and ``ω = ‖a‖ / ‖v‖``, the turn rate of a
    harmonic motion (‖a‖ = ω‖v‖; the relation the recursive ω̂ averages). This needs only
    the curvature of the arc: fitting ω from the harmonic model directly rests on its jerk
    ω³R, which is noise over a few tenths of a second. The state is then carried from the
    window's middle to τ = 0 with the harmonic transition. ω ≈ 0 for a straight line (the
    CA model); None for a standing pad (‖v‖ ≈ 0: no turn rate) or ω beyond ``omega_max``.
    """
    tm = float(np.mean(ts))
    tau = ts - tm
    cols = [np.ones_like(tau), tau, 0.5 * tau * tau]
    if len(ts) >= 12:
        # a cubic term takes up the jerk, so a long arc's a is not biased by it
        cols.append(tau * tau * tau / 6.0)
    m = np.column_stack(cols)
    coef, _, rank, _ = np.linalg.lstsq(m, xy, rcond=None)
    if rank < len(cols):
        return None
    v2 = float(coef[1, 0] ** 2 + coef[1, 1] ** 2)
    a2 = float(coef[2, 0] ** 2 + coef[2, 1] ** 2)
    if v2 <= 1e-6:
        return None
    w = math.sqrt(a2 / v2)
    if w > omega_max_rad_s:
        return None
    if w * float(ts[-1] - ts[0]) > 1.2:
        # a long arc (or one with a gap): a polynomial bends it wrongly; refine with the
        # harmonic model itself, now well conditioned, on ±50 % around the polynomial's ω
        return _fit_sinusoid(ts, xy, w, omega_max_rad_s)
    a01, a02, a11, a12, a21, a22 = transition(-tm, w, 0.0)
    states = []
    for i in (0, 1):
        p, v, a = float(coef[0, i]), float(coef[1, i]), float(coef[2, i])
        states.append((p + a01 * v + a02 * a, a11 * v + a12 * a, a21 * v + a22 * a))
    return w, states


def _fit_sinusoid(ts: np.ndarray, xy: np.ndarray, w0: float, omega_max_rad_s: float
                  ) -> tuple[float, list[tuple[float, float, float]]]:
    """``p = c + A cos ωτ + B sin ωτ`` per axis, one ω on a grid around ``w0`` refined by a
    parabola through the residual's minimum; the state at τ = 0 is (c + A, Bω, −Aω²)."""
    grid = np.linspace(0.5 * w0, min(1.5 * w0, omega_max_rad_s), 41)

    def solve(w: float) -> tuple[np.ndarray, float]:
        m = np.column_stack([np.ones_like(ts), np.cos(w * ts), np.sin(w * ts)])
        coef, *_ = np.linalg.lstsq(m, xy, rcond=None)
        r = xy - m @ coef
        return coef, float(np.sum(r * r))

    res = np.array([solve(float(w))[1] for w in grid])
    k = int(np.argmin(res))
    w = float(grid[k])
    if 0 < k < len(grid) - 1:
        r0, r1, r2 = res[k - 1], res[k], res[k + 1]
        den = r0 - 2.0 * r1 + r2
        if den > 0.0:
            w += 0.5 * float(grid[1] - grid[0]) * (r0 - r2) / den
    coef, _ = solve(w)
    return w, [(float(coef[0, i] + coef[1, i]), float(coef[2, i] * w),
                float(-coef[1, i] * w * w)) for i in (0, 1)]
