"""Input generators for the supervisor, garbage included (NaN, Inf, huge, tiny, wrong shapes).

Two sources: hypothesis strategies (shrinkable, for the tick under test) and a numpy
``Generator`` twin (cheap, for the ticks that set the supervisor's state up). Both draw from
the same kinds of values. Strategies are built once at import: building them per draw
costs more than the supervisor step.
"""

from __future__ import annotations

import math
import struct

import numpy as np
from hypothesis import strategies as st

from safety.actions import Operator
from safety.messages import SupervisorInput

SPECIAL = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-308, 5e-324, 0.0, -0.0, 1e20, -7e15)

sane = st.floats(-5.0, 5.0, allow_nan=False)
special = st.sampled_from(SPECIAL)
anything = st.one_of(special, st.floats(allow_nan=True, allow_infinity=True))
num = st.one_of(sane, sane, sane, special)


def _vec(n: int) -> st.SearchStrategy[np.ndarray]:
    good = st.tuples(*([sane] * n)).map(np.array)
    bad = st.tuples(*([num] * n)).map(np.array)
    wrong = st.sampled_from((np.zeros(0), np.zeros(n + 1), np.zeros((1, n)), np.zeros(n)))
    return st.one_of(good, bad, bad, wrong)


def _unit(q: tuple[float, ...]) -> np.ndarray:
    """Normalized when the values allow it; garbage stays garbage (that is the point)."""
    n = math.sqrt(sum(v * v for v in q)) if all(abs(v) < 1e100 for v in q) else math.nan
    return np.array(q) / n if n > 1e-6 else np.array(q)


VEC3 = _vec(3)
QUAT = st.one_of(st.tuples(*([st.floats(-1.0, 1.0)] * 4)).map(_unit), _vec(4))
TAKEN_AGO = st.one_of(st.none(), st.floats(-0.2, 3.0), st.floats(-0.2, 3.0), special)
THRUST = st.one_of(st.floats(-0.5, 1.5), num)
BATTERY = st.one_of(st.floats(0.0, 1.0), special)
OPERATOR = st.sampled_from(Operator)
LOGIC_Q = st.integers(0, 2)
DT = st.one_of(st.floats(0.0, 0.05), st.floats(0.0, 0.05), st.floats(-1.0, 1.0), anything)


@st.composite
def supervisor_input(draw: st.DrawFn, t_s: float) -> SupervisorInput:
    """An input at time ``t_s`` whose data were taken some (garbage) time ago."""

    def taken() -> float | None:
        a = draw(TAKEN_AGO)
        return None if a is None else t_s - a

    return SupervisorInput(
        t_s=t_s,
        p_enu_m=draw(VEC3), v_enu_m_s=draw(VEC3), q_wxyz=draw(QUAT),
        cmd_q_wxyz=draw(QUAT), cmd_thrust_norm=draw(THRUST),
        cmd_t_s=taken(), t_pose_s=taken(), t_camera_s=taken(), t_marker_s=taken(),
        t_telemetry_s=taken(), t_attitude_s=taken(), t_heartbeat_s=taken(),
        t_flight_mode_s=taken(), telemetry_tasks_ok=draw(st.booleans()),
        armed=draw(st.booleans()), link_ok=draw(st.booleans()),
        ground_link_ok=draw(st.booleans()), logic_q=draw(LOGIC_Q),
        t_landing_start_s=taken(), estimator_converged=draw(st.booleans()),
        battery_frac=draw(BATTERY), operator=draw(OPERATOR), signal_abort=draw(st.booleans()),
    )


class ByteDecoder:
    """Supervisor inputs decoded from hypothesis bytes: one draw per example, so 10⁴ examples
    fit in seconds (a strategy per field costs ~50 µs a draw). Each number is a selector byte
    then its value: plausible (uniform in ±scale), special (NaN, ±Inf, ±1e308, subnormal...)
    or raw IEEE-754 bits (anything at all). All-zero bytes (where shrinking goes) decode to
    plausible values, so a shrunk failure shows only the garbage that matters.
    """

    def __init__(self, data: bytes) -> None:
        self._data = data
        self._i = 0
        # Half the examples fly healthy (fresh data, links up, operator quiet) so that the
        # controller's path, where only the command is garbage, gets its share.
        self.healthy = self.byte() < 128

    def _take(self, n: int) -> bytes:
        chunk = self._data[self._i:self._i + n]
        self._i += n
        return chunk.ljust(n, b"\0")

    def byte(self) -> int:
        return self._take(1)[0]

    def flag(self, p_true: float = 0.8) -> bool:
        return self.byte() < 256 * p_true

    def plain(self, lo: float, hi: float) -> float:
        """A plausible number only, uniform in [lo, hi]."""
        return lo + (hi - lo) * int.from_bytes(self._take(4), "little") / 2**32

    def num(self, lo: float = -5.0, hi: float = 5.0) -> float:
        sel = self.byte()
        if sel < 170:
            return lo + (hi - lo) * int.from_bytes(self._take(4), "little") / 2**32
        if sel < 230:
            return SPECIAL[self.byte() % len(SPECIAL)]
        return struct.unpack("<d", self._take(8))[0]

    def vec(self, n: int, lo: float = -5.0, hi: float = 5.0) -> np.ndarray:
        sel = self.byte()
        if sel < 240:
            return np.array([self.num(lo, hi) for _ in range(n)])
        return (np.zeros(0), np.zeros(n + 1), np.zeros((1, n)), np.zeros(n))[sel % 4]

    def position(self) -> np.ndarray:
        """Mostly inside the default fence (so the controller's path is exercised)."""
        if self.byte() < 200:
            return np.array([self.num(-2.5, 2.5), self.num(-2.5, 2.5), self.num(0.0, 3.5)])
        return self.vec(3)

    def quat(self) -> np.ndarray:
        sel = self.byte()
        if sel < 150:
            return _unit(tuple(self.num(-1.0, 1.0) for _ in range(4)))
        if sel < 220:  # within ~40° of level, any yaw
            return _unit((1.0, self.num(-0.35, 0.35), self.num(-0.35, 0.35), self.num(-3, 3)))
        return self.vec(4)

    def taken(self, t_s: float) -> float | None:
        sel = self.byte()
        if sel < 15:
            return None
        if sel < 200:  # fresh, as in a healthy flight
            return t_s - self.num(0.0, 0.06)
        return t_s - self.num(-0.2, 3.0)

    def supervisor_input(self, t_s: float) -> SupervisorInput:
        if self.healthy:
            p = self.plain
            return SupervisorInput(
                t_s=t_s, p_enu_m=np.array([p(-2.0, 2.0), p(-2.0, 2.0), p(0.5, 3.0)]),
                v_enu_m_s=np.array([p(-0.5, 0.5), p(-0.5, 0.5), p(-0.5, 0.5)]),
                q_wxyz=_unit((1.0, p(-0.2, 0.2), p(-0.2, 0.2), p(-3.0, 3.0))),
                cmd_q_wxyz=self.quat(), cmd_thrust_norm=self.num(-0.5, 1.5),
                cmd_t_s=t_s - p(0.0, 0.05), t_pose_s=t_s - p(0.0, 0.05),
                t_telemetry_s=t_s - p(0.0, 0.05), t_attitude_s=t_s - p(0.0, 0.05),
                t_heartbeat_s=t_s - p(0.0, 1.0), t_flight_mode_s=t_s - p(0.0, 1.0),
                battery_frac=p(0.5, 1.0),
                logic_q=self.byte() % 3)
        ops = list(Operator)
        return SupervisorInput(
            t_s=t_s, p_enu_m=self.position(), v_enu_m_s=self.vec(3, -1.5, 1.5),
            q_wxyz=self.quat(), cmd_q_wxyz=self.quat(), cmd_thrust_norm=self.num(-0.5, 1.5),
            cmd_t_s=self.taken(t_s), t_pose_s=self.taken(t_s), t_camera_s=self.taken(t_s),
            t_marker_s=self.taken(t_s), t_telemetry_s=self.taken(t_s),
            t_attitude_s=self.taken(t_s), t_heartbeat_s=self.taken(t_s),
            t_flight_mode_s=self.taken(t_s), telemetry_tasks_ok=self.flag(0.97),
            armed=self.flag(0.9), link_ok=self.flag(0.95), ground_link_ok=self.flag(0.9),
            logic_q=self.byte() % 3, t_landing_start_s=self.taken(t_s) if self.flag(0.3)
            else None, estimator_converged=self.flag(0.95), battery_frac=self.num(0.0, 1.0),
            operator=ops[self.byte() % len(ops)] if self.flag(0.1) else Operator.NONE,
            signal_abort=not self.flag(0.97),
        )

    def dt(self) -> float:
        """A tick interval: mostly nominal, sometimes late, zero, backwards or garbage."""
        sel = self.byte()
        if self.healthy:
            return self.plain(0.0, 0.04)
        if sel < 180:
            return self.num(0.0, 0.05)
        if sel < 230:
            return self.num(-1.0, 1.0)
        return self.num()
