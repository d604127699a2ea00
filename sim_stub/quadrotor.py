"""The follower plant: seed eqs. (1)–(3) plus what a PX4 quadrotor adds between setpoint and motion.

World frame ENU, body frame FLU, quaternions scalar-first ``(w, x, y, z)`` body → world.

Two attitude models (``model``):

* ``"px4"`` (the default: every scenario and dry run) — the setpoint reaches PX4
  ``link.setpoint_delay_s`` late (MAVLink), then PX4's attitude and rate controllers, its
  allocator with roll/pitch-first desaturation, four lagged motors on a thrust curve and a rigid
  body with inertia (:mod:`sim_stub.px4_plant`; PX4 parameter names in ``px4``). No tilt cap:
  PX4 applies ``MPC_TILTMAX_AIR`` in its position controller, not to offboard attitude
  setpoints.
* ``"first_order"`` (the old benchmark vehicle, kept for the tests that need a simple plant) —
  the setpoint tilted back to ``tilt_max_deg``, first-order attitude tracking with time
  constant ``attitude_tau_s`` and rate limits ``rate_max_rad_s``/``yaw_rate_max_rad_s``;
  thrust linear through the hover thrust, capped at ``thrust_to_weight · m g``.

Shared by both:

* **Thrust** — at full command each rotor gives ``m g / (4 hover_thrust_norm)`` (PX4's
  ``MPC_THR_HOVER`` hovers), first-order motor lag ``thrust_tau_s``.
* **Translation** — eq. (3), ``m v̇ = −m g e3 + t R e3 + f_e``, where ``f_e`` is the given
  external force (wind, ...) minus linear drag ``m · drag_per_s · v``.
* **Ground contact** — a :class:`Ground` under the vehicle (floor, or a pad moving with the
  carrier): the vehicle cannot sink below it, rests on it moving with its velocity, and the
  relative vertical speed at the first contact is reported.

What the app sees of this state (EKF2 lag and noise, telemetry delay) is
:mod:`sim_stub.estimate`. Pure and deterministic: time only advances through
``step(dt_s, ...)``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from mocap.base.frames import quat_multiply, quat_normalize, quat_step_body_rates
from mocap.base.tomlconf import bounds, positive
from sim_stub.estimate import LinkParams
from sim_stub.px4_control import Px4Gains
from sim_stub.px4_plant import Px4Rotors

G_M_S2 = 9.81


@dataclass(frozen=True)
class QuadrotorParams:
    """The simulated follower; the defaults are the benchmark vehicle.

    A 1 kg quad X (arm 0.2 m), hover at 0.5 (T/W 2.0), PX4's default attitude and rate gains,
    30 ms motors, 10 ms setpoint delay, 10 ms EKF lag: the vehicle of both tables.
    """

    model: Literal["px4", "first_order"] = "px4"
    mass_kg: float = field(default=1.0, metadata=positive())
    # PX4 MPC_THR_HOVER: the thrust_norm that hovers (linear thrust model).
    hover_thrust_norm: float = field(default=0.5, metadata=bounds(0.05, 1.0))
    # Thrust available at full command, over weight; the thrust is capped there.
    thrust_to_weight: float = field(default=2.0, metadata=bounds(1.0, 10.0, lo_open=True))
    # first_order: setpoints tilted beyond this are limited; both: the runner's tilt failure.
    tilt_max_deg: float = field(default=50.0, metadata=bounds(1.0, 89.0))
    # first_order only: attitude tracking time constant and rate limits.
    attitude_tau_s: float = field(default=0.1, metadata=positive())
    # Body-rate limits: PX4 MC_ROLLRATE_MAX = MC_PITCHRATE_MAX = 220 deg/s, MC_YAWRATE_MAX = 200.
    rate_max_rad_s: float = field(default=math.radians(220.0), metadata=positive())
    yaw_rate_max_rad_s: float = field(default=math.radians(200.0), metadata=positive())
    # Motor/ESC lag from commanded to produced thrust (per rotor in the px4 model).
    thrust_tau_s: float = field(default=0.03, metadata=bounds(0.0, 1.0))
    # px4 model: the airframe (quad X) and the real motors' thrust curve f·s² + (1−f)·s.
    arm_length_m: float = field(default=0.2, metadata=bounds(0.02, 2.0))
    inertia_kg_m2: tuple[float, float, float] = field(default=(0.011, 0.011, 0.021),
                                                      metadata=positive())
    # PX4 CA_ROTORn_KM default: reaction torque per newton of thrust
    yaw_moment_per_thrust_m: float = field(default=0.05, metadata=bounds(0.0, 0.2))
    motor_curve_fac: float = field(default=0.3, metadata=bounds(0.0, 1.0))
    px4: Px4Gains = field(default_factory=Px4Gains)
    link: LinkParams = field(default_factory=LinkParams)
    # Linear drag: a_drag = -drag_per_s * v (air at rest; wind enters as an external force).
    drag_per_s: float = field(default=0.1, metadata=bounds(0.0, 5.0))
    g_m_s2: float = field(default=G_M_S2, metadata=positive())

    @property
    def thrust_max_n(self) -> float:
        """Thrust at full command: the cap of the first-order model; four full rotors (px4)."""
        if self.model == "px4":
            return self.mass_kg * self.g_m_s2 / self.hover_thrust_norm
        return self.thrust_to_weight * self.mass_kg * self.g_m_s2

    @property
    def tilt_max_rad(self) -> float:
        return math.radians(self.tilt_max_deg)

    def thrust_n_of_norm(self, thrust_norm: float) -> float:
        """Steady thrust (N) for a normalized command: linear through the hover point, capped."""
        t = max(0.0, min(1.0, float(thrust_norm))) / self.hover_thrust_norm
        return min(t * self.mass_kg * self.g_m_s2, self.thrust_max_n)


@dataclass
class QuadrotorState:
    """Plant state; ``q_wxyz`` is body FLU → world ENU, ``thrust_n`` the produced thrust."""

    p_enu_m: np.ndarray
    v_enu_m_s: np.ndarray
    q_wxyz: np.ndarray
    omega_flu_rad_s: np.ndarray
    thrust_n: float
    on_ground: bool = False

    @classmethod
    def hovering(cls, params: QuadrotorParams, p_enu_m: np.ndarray | None = None,
                 yaw_rad: float = 0.0) -> QuadrotorState:
        """Level, at rest, producing the hover thrust (the benchmark's start)."""
        p = np.zeros(3) if p_enu_m is None else np.asarray(p_enu_m, dtype=float).copy()
        return cls(p_enu_m=p, v_enu_m_s=np.zeros(3),
                   q_wxyz=np.array([math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)]),
                   omega_flu_rad_s=np.zeros(3), thrust_n=params.mass_kg * params.g_m_s2)


@dataclass(frozen=True)
class Ground:
    """The surface under the vehicle at this step: its height and its velocity (world ENU).

    The floor is ``Ground(0.0)``; a carrier's pad is ``Ground(pad_z, v_pad)`` while the vehicle
    is above the pad's footprint. The caller decides which surface is under the vehicle.
    """

    height_m: float
    v_enu_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class Touchdown:
    """First contact with a surface: when and how fast (relative to the surface)."""

    t_s: float
    v_rel_enu_m_s: np.ndarray  # vehicle velocity minus surface velocity at contact

    @property
    def vz_m_s(self) -> float:
        """Relative vertical speed at contact (negative: moving down onto the surface)."""
        return float(self.v_rel_enu_m_s[2])


def limit_tilt(q_sp_wxyz: np.ndarray, tilt_max_rad: float) -> np.ndarray:
    """Tilt a setpoint back to ``tilt_max_rad`` about the horizontal axis, keeping its heading."""
    w, x, y, z = np.asarray(q_sp_wxyz, dtype=float).tolist()
    # Body z axis in the world: third column of R(q).
    zx = 2 * (x * z + w * y)
    zy = 2 * (y * z - w * x)
    zz = 1 - 2 * (x * x + y * y)
    tilt = math.acos(max(-1.0, min(1.0, zz)))
    if tilt <= tilt_max_rad:
        return np.array([w, x, y, z])
    # Rotation axis e3 × z_b (horizontal); rotate back by (tilt - max) in the world frame.
    ax, ay = -zy, zx
    n = math.hypot(ax, ay)
    if n < 1e-12:  # upside down: any horizontal axis
        ax, ay, n = 1.0, 0.0, 1.0
    half = -(tilt - tilt_max_rad) / 2
    s = math.sin(half) / n
    cw, cx, cy = math.cos(half), ax * s, ay * s
    return quat_normalize(quat_multiply(np.array([cw, cx, cy, 0.0]), np.array([w, x, y, z])))


class Quadrotor:
    """The follower: one :meth:`step` per fixed physics step (the runner owns time)."""

    def __init__(self, params: QuadrotorParams, state: QuadrotorState | None = None) -> None:
        self.params = params
        self.state = state if state is not None else QuadrotorState.hovering(params)
        self.t_s = 0.0
        self.touchdown: Touchdown | None = None  # first contact since construction
        # The setpoint is usually held for several physics steps: limit its tilt once.
        self._sp_key: tuple[float, ...] | None = None
        self._sp_limited: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self._thrust_key: float | None = None
        self._thrust_cmd_n = 0.0
        # MAVLink: setpoints reach PX4 this late (a FIFO of (time due, q, thrust))
        self._delay_s = params.link.setpoint_delay_s
        self._fifo: deque[tuple[float, tuple[float, ...], float]] = deque()
        self._applied: tuple[tuple[float, ...], float] | None = None
        self.rotors: Px4Rotors | None = None
        if params.model == "px4":
            self.rotors = Px4Rotors(
                params.px4, params.mass_kg, params.g_m_s2, params.hover_thrust_norm,
                params.arm_length_m, params.inertia_kg_m2, params.yaw_moment_per_thrust_m,
                params.motor_curve_fac, params.thrust_tau_s, self.state.thrust_n)

    def set_px4_gains(self, gains: Px4Gains) -> None:
        """PX4's attitude/rate parameters changed (the stub's PARAM protocol)."""
        if self.rotors is not None:
            self.rotors.set_gains(gains)

    def _delayed(self, q_sp: tuple[float, ...], thrust_norm: float
                 ) -> tuple[tuple[float, ...], float]:
        """The setpoint PX4 acts on now: the one sent ``setpoint_delay_s`` ago."""
        if self._delay_s <= 0.0:
            return q_sp, thrust_norm
        last = self._fifo[-1] if self._fifo else None
        if last is None or last[1] != q_sp or last[2] != thrust_norm:
            self._fifo.append((self.t_s + self._delay_s, q_sp, thrust_norm))
        while self._fifo and self._fifo[0][0] <= self.t_s + 1e-12:
            _, q, t = self._fifo.popleft()
            self._applied = (q, t)
        if self._applied is None:  # nothing has arrived yet: PX4 holds what it had
            return tuple(self.state.q_wxyz.tolist()), self._hover_norm_of_state()
        return self._applied

    def _hover_norm_of_state(self) -> float:
        return float(self.state.thrust_n) / self.params.thrust_max_n

    def step(self, dt_s: float, q_sp_wxyz: np.ndarray, thrust_norm: float,
             f_ext_enu_n: np.ndarray | None = None, ground: Ground | None = None
             ) -> QuadrotorState:
        """Advance ``dt_s`` holding the setpoint (``q_sp_wxyz`` body FLU → world ENU, thrust in
        [0, 1]); ``f_ext_enu_n`` is the external force, ``ground`` the surface under the vehicle.
        """
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        st = self.state
        key, thrust_norm = self._delayed(tuple(np.asarray(q_sp_wxyz, dtype=float).tolist()),
                                         float(thrust_norm))

        if self.rotors is not None:
            (w, x, y, z), (wx, wy, wz), thrust = self.rotors.step(
                dt_s, tuple(st.q_wxyz.tolist()), tuple(st.omega_flu_rad_s.tolist()),
                key, thrust_norm, landed=st.on_ground)
        else:
            (w, x, y, z), (wx, wy, wz), thrust = self._first_order(dt_s, key, thrust_norm)
        return self._translate(dt_s, w, x, y, z, wx, wy, wz, thrust, f_ext_enu_n, ground)

    def _first_order(self, dt_s: float, key: tuple[float, ...], thrust_norm: float):
        """The old benchmark vehicle: first-order attitude, linear capped thrust."""
        prm = self.params
        st = self.state
        w, x, y, z = st.q_wxyz.tolist()
        # --- attitude: eq. (1) with first-order tracking and rate limits -------------------
        if key != self._sp_key:
            self._sp_key = key
            self._sp_limited = tuple(limit_tilt(np.array(key), prm.tilt_max_rad).tolist())
        sw, sx, sy, sz = self._sp_limited
        # q_err = q^-1 ⊗ q_sp (body frame)
        ew = w * sw + x * sx + y * sy + z * sz
        ex = w * sx - x * sw - y * sz + z * sy
        ey = w * sy + x * sz - y * sw - z * sx
        ez = w * sz - x * sy + y * sx - z * sw
        if ew < 0.0:  # shortest way round
            ew, ex, ey, ez = -ew, -ex, -ey, -ez
        vn = math.sqrt(ex * ex + ey * ey + ez * ez)
        if vn > 1e-12:
            angle = 2.0 * math.atan2(vn, ew)
            # Exact first-order decay over the step: cover (1 - e^{-dt/tau}) of the error.
            k = angle / vn * (1.0 - math.exp(-dt_s / prm.attitude_tau_s)) / dt_s
            wx, wy, wz = ex * k, ey * k, ez * k
        else:
            wx = wy = wz = 0.0
        rmax, ymax = prm.rate_max_rad_s, prm.yaw_rate_max_rad_s
        wx = max(-rmax, min(rmax, wx))
        wy = max(-rmax, min(rmax, wy))
        wz = max(-ymax, min(ymax, wz))
        w, x, y, z = quat_step_body_rates((w, x, y, z), wx, wy, wz, dt_s)

        # --- thrust: linear through hover, T/W cap, first-order lag -------------------------
        if thrust_norm != self._thrust_key:
            self._thrust_key = thrust_norm
            self._thrust_cmd_n = prm.thrust_n_of_norm(thrust_norm)
        t_cmd = self._thrust_cmd_n
        if prm.thrust_tau_s > 0.0:
            lag = 1.0 - math.exp(-dt_s / prm.thrust_tau_s)
            thrust = st.thrust_n + (t_cmd - st.thrust_n) * lag
        else:
            thrust = t_cmd
        return (w, x, y, z), (wx, wy, wz), thrust

    def _translate(self, dt_s: float, w: float, x: float, y: float, z: float, wx: float,
                   wy: float, wz: float, thrust: float, f_ext_enu_n: np.ndarray | None,
                   ground: Ground | None) -> QuadrotorState:
        prm = self.params
        st = self.state
        # --- translation: eq. (3), semi-implicit Euler on the new attitude and thrust -------
        m = prm.mass_kg
        a_t = thrust / m
        px, py, pz = st.p_enu_m.tolist()
        vx, vy, vz = st.v_enu_m_s.tolist()
        fx = fy = fz = 0.0
        if f_ext_enu_n is not None:
            fx, fy, fz = np.asarray(f_ext_enu_n, dtype=float).tolist()
        d = prm.drag_per_s
        ax = a_t * 2 * (x * z + w * y) + fx / m - d * vx
        ay = a_t * 2 * (y * z - w * x) + fy / m - d * vy
        az = a_t * (1 - 2 * (x * x + y * y)) - prm.g_m_s2 + fz / m - d * vz
        vx, vy, vz = vx + ax * dt_s, vy + ay * dt_s, vz + az * dt_s
        px, py, pz = px + vx * dt_s, py + vy * dt_s, pz + vz * dt_s

        # --- ground contact -----------------------------------------------------------------
        on_ground = False
        if ground is not None and pz <= ground.height_m:
            gvx, gvy, gvz = np.asarray(ground.v_enu_m_s, dtype=float).tolist()
            if vz - gvz <= 0.0:  # moving into the surface (or resting on it)
                if not st.on_ground and self.touchdown is None:
                    self.touchdown = Touchdown(
                        t_s=self.t_s + dt_s,
                        v_rel_enu_m_s=np.array([vx - gvx, vy - gvy, vz - gvz]))
                # Rests on the surface and moves with it (no sliding, no bounce).
                pz = ground.height_m
                vx, vy, vz = gvx, gvy, gvz
                on_ground = True

        self.t_s += dt_s
        self.state = QuadrotorState(
            p_enu_m=np.array([px, py, pz]), v_enu_m_s=np.array([vx, vy, vz]),
            q_wxyz=np.array([w, x, y, z]), omega_flu_rad_s=np.array([wx, wy, wz]),
            thrust_n=thrust, on_ground=on_ground)
        return self.state
