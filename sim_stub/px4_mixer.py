"""PX4's control allocation for a quadrotor X: effectiveness, normalized inverse, desaturation.

Body frame FLU (PX4 works in FRD; the X layout is symmetric, so only the signs of the pitch and
yaw rows differ and the allocation is the same up to those signs). The structure follows
PX4's control allocator (docs/stub-vehicle.md, "The PX4 plant"):

* **Effectiveness** ``B`` (rows roll, pitch, yaw torque, collective thrust) of four rotors at
  ``(±L/√2, ±L/√2)``, each giving ``thrust_max_n`` at full command and a yaw reaction torque
  ``yaw_moment_per_thrust_m · T`` (PX4 ``CA_ROTORn_CT`` / ``CA_ROTORn_KM``).
* **Normalized pseudo-inverse** (``ControlAllocationPseudoInverse::
  updateControlAllocationMatrixScale``): roll and pitch columns scaled together so that their
  norm is that of ``n/2`` unit entries, yaw by its largest entry, thrust by the mean rotor
  norm — a torque command of ±1 is "full authority" and a thrust of 0.5 puts every rotor at 0.5.
* **Sequential desaturation with airmode off** (``ControlAllocationSequentialDesaturation::
  mixAirmodeDisabled`` and ``mixYaw``, ``MC_AIRMODE = 0``): mix roll, pitch and thrust; reduce
  the thrust only (never raise it) to unsaturate; then give up roll, then pitch; then add yaw,
  desaturated along its own column with 15 % headroom above full (``MINIMUM_YAW_MARGIN``), and
  reduce the thrust once more; finally clip to [0, 1]. Roll and pitch therefore keep their
  authority and yaw is what is given up first.

Pure floats (four rotors): this runs at every physics step of the fast simulator.
"""

from __future__ import annotations

import math

import numpy as np

# PX4 ControlAllocationSequentialDesaturation: headroom given to yaw above full output.
MINIMUM_YAW_MARGIN = 0.15
# computeDesaturationGain ignores actuators weaker than this along the desaturation vector.
_WEAK = 0.2

Vec4 = list[float]


def rotor_layout_x(arm_length_m: float) -> tuple[tuple[float, float, float], ...]:
    """Quad X rotors ``(x_m, y_m, spin)`` in FLU; spin +1 turns counter-clockwise seen from above
    (its reaction torque yaws the body clockwise: −z). PX4's order: front-right, rear-left,
    front-left, rear-right."""
    d = arm_length_m / math.sqrt(2.0)
    return ((d, -d, 1.0), (-d, d, 1.0), (d, d, -1.0), (-d, -d, -1.0))


def effectiveness(layout: tuple[tuple[float, float, float], ...], thrust_max_n: float,
                  yaw_moment_per_thrust_m: float) -> np.ndarray:
    """``B``: (roll, pitch, yaw torque in N·m, thrust in N) per unit rotor command."""
    cols = []
    for x, y, spin in layout:
        # thrust T along +z at (x, y): torque r × T e3 = (y T, −x T, 0); reaction −spin·km·T
        cols.append([y, -x, -spin * yaw_moment_per_thrust_m, 1.0])
    return np.array(cols, dtype=float).T * thrust_max_n


def normalized_mix(b: np.ndarray) -> list[list[float]]:
    """PX4's normalized pseudo-inverse of ``B`` (rows rotors, columns roll, pitch, yaw, thrust)."""
    mix = np.linalg.pinv(b)
    n = mix.shape[0]
    rp = math.sqrt(max(float(mix[:, 0] @ mix[:, 0]), float(mix[:, 1] @ mix[:, 1])) / (n / 2.0))
    mix[:, 0] /= rp
    mix[:, 1] /= rp
    mix[:, 2] /= float(np.max(mix[:, 2]))
    mix[:, 3] /= float(np.mean(np.abs(mix[:, 3])))
    mix[np.abs(mix) < 1e-3] = 0.0
    return mix.tolist()


def _gain(vec: Vec4, u: Vec4, hi: float) -> float:
    """computeDesaturationGain: the move along ``vec`` that best brings ``u`` into [0, hi]."""
    k_min = k_max = 0.0
    for vi, ui in zip(vec, u, strict=True):
        if abs(vi) < _WEAK:
            continue
        if ui < 0.0:
            k = -ui / vi
            k_min, k_max = min(k_min, k), max(k_max, k)
        if ui > hi:
            k = (hi - ui) / vi
            k_min, k_max = min(k_min, k), max(k_max, k)
    return k_min + k_max


def _desaturate(u: Vec4, vec: Vec4, hi: float = 1.0, reduce_only: bool = False) -> float:
    """desaturateActuators: a full step and a half step along ``vec``; returns the gain used.
    ``reduce_only`` (thrust): never move along +vec (PX4's "only reduce thrust")."""
    g1 = _gain(vec, u, hi)
    if reduce_only and g1 > 0.0:
        return 0.0
    for i in range(4):
        u[i] += g1 * vec[i]
    g2 = 0.5 * _gain(vec, u, hi)
    if reduce_only and g2 > 0.0:
        g2 = 0.0
    for i in range(4):
        u[i] += g2 * vec[i]
    return g1 + g2


class Mixer:
    """Torque (normalized, roll/pitch/yaw in [−1, 1]) and thrust [0, 1] → rotor commands [0, 1]."""

    def __init__(self, arm_length_m: float, thrust_max_n: float,
                 yaw_moment_per_thrust_m: float) -> None:
        self.layout = rotor_layout_x(arm_length_m)
        bm = effectiveness(self.layout, thrust_max_n, yaw_moment_per_thrust_m)
        m = normalized_mix(bm)
        self.cols = [[m[i][j] for i in range(4)] for j in range(4)]  # roll, pitch, yaw, thrust
        # the allocated torque per unit normalized command (N·m), for the saturation flags
        self.torque_per_unit = [float(bm[j] @ np.array(self.cols[j])) for j in range(3)]
        self.b: list[list[float]] = bm.tolist()

    def allocate(self, roll: float, pitch: float, yaw: float, thrust: float
                 ) -> tuple[Vec4, tuple[float, float, float] | None]:
        """Rotor commands and the (roll, pitch, yaw) actually allocated, in command units
        (``None`` when nothing saturated: all of the demand was allocated)."""
        cr, cp, cy, ct = self.cols
        u = [cr[i] * roll + cp[i] * pitch + ct[i] * thrust for i in range(4)]
        # Fast path: nothing saturates with yaw added, so every desaturation gain is zero
        full = [u[i] + cy[i] * yaw for i in range(4)]
        if min(full) >= 0.0 and max(full) <= 1.0:
            return full, None
        _desaturate(u, ct, reduce_only=True)
        _desaturate(u, cr)
        _desaturate(u, cp)
        # mixYaw: add yaw, give it up first (with headroom), then reduce thrust again
        for i in range(4):
            u[i] += cy[i] * yaw
        _desaturate(u, cy, hi=1.0 + MINIMUM_YAW_MARGIN)
        _desaturate(u, ct, reduce_only=True)
        for i in range(4):
            u[i] = 0.0 if u[i] < 0.0 else (1.0 if u[i] > 1.0 else u[i])
        b = self.b
        got = (sum(b[0][i] * u[i] for i in range(4)) / self.torque_per_unit[0],
               sum(b[1][i] * u[i] for i in range(4)) / self.torque_per_unit[1],
               sum(b[2][i] * u[i] for i in range(4)) / self.torque_per_unit[2])
        return u, got
