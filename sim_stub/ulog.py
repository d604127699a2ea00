"""The stub's own flight log in PX4's ULog format, so ``aaal report --ulog`` is tested on a file
written the way PX4's logger writes one.

Format (PX4 docs, "ULog File Format", dev_log/ulog_file_format): little endian; a 16-byte
header (magic ``ULog`` 0x01 0x12 0x35, version 1, uint64 start time in µs); then definitions —
the Flag Bits message ``B`` first (compat/incompat flags, appended offsets: all zero), Info
``I`` (``char[N] sys_name`` …), Format ``F`` (``name:type field;type field;...``, the first
field ``uint64_t timestamp``) and Add Logged ``A`` (multi_id, msg_id, name); then data —
``D`` (msg_id + the packed fields) and Logged String ``L`` (level as an ASCII digit, uint64
timestamp, text). Every message starts with ``uint16 msg_size`` (payload bytes) and
``uint8 msg_type``. Timestamps are the vehicle's boot time in µs, what its MAVLink
``time_boot_ms`` counts.

Only the topics the report overlays are written, with PX4's topic and field names and frames
(NED/FRD): ``vehicle_attitude`` (q), ``vehicle_attitude_setpoint`` (q_d, thrust_body),
``vehicle_local_position`` (x, y, z, vx, vy, vz: EKF2's estimate; the stub's is its truth),
``vehicle_status`` (nav_state, arming_state, failsafe) and the stub's events as log lines.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO

import numpy as np

from mocap.base.frames import enu_to_ned, quat_enu_flu_to_ned_frd

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1

_TYPES = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i", "uint16_t": "H",
          "int16_t": "h", "uint8_t": "B", "int8_t": "b", "float": "f", "double": "d",
          "bool": "?", "char": "c"}

# PX4 vehicle_status.msg
NAV_STATE = {"MANUAL": 0, "POSCTL": 2, "HOLD": 4, "RTL": 5, "DESCEND": 12, "OFFBOARD": 14,
             "TAKEOFF": 17, "LAND": 18}
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
LOG_INFO, LOG_WARNING, LOG_ERR = ord("6"), ord("4"), ord("3")


class ULogWriter:
    """Writes one ULog file: :meth:`topics` definitions first, then :meth:`data` and
    :meth:`log`."""

    def __init__(self, path: str | Path, t_start_us: int = 0,
                 info: dict[str, str] | None = None) -> None:
        self._fh: BinaryIO = open(path, "wb")  # noqa: SIM115 - closed by close()
        self._fh.write(MAGIC + bytes([VERSION]) + struct.pack("<Q", int(t_start_us)))
        self._msg(b"B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))
        for key, value in (info or {}).items():
            k = f"char[{len(value.encode())}] {key}".encode()
            self._msg(b"I", struct.pack("<B", len(k)) + k + value.encode())
        self._topics: dict[str, tuple[int, struct.Struct]] = {}

    def _msg(self, kind: bytes, payload: bytes) -> None:
        self._fh.write(struct.pack("<HB", len(payload), kind[0]) + payload)

    def topics(self, defs: dict[str, list[tuple[str, str]]]) -> None:
        """Define each topic with ``(type, field)`` pairs after ``uint64_t timestamp`` (arrays
        as ``float[4]``) and subscribe it (multi_id 0). Every Format message comes before the
        first Add Logged one: a reader takes the first ``A`` as the start of the data."""
        for name, fields in defs.items():
            text = f"{name}:uint64_t timestamp;" + "".join(f"{t} {f};" for t, f in fields)
            self._msg(b"F", text.encode())
        for name, fields in defs.items():
            fmt = "<Q"
            for tp, _ in fields:
                base, _, n = tp.partition("[")
                fmt += (n.rstrip("]") if n else "") + _TYPES[base]
            msg_id = len(self._topics)
            self._msg(b"A", struct.pack("<BH", 0, msg_id) + name.encode())
            self._topics[name] = (msg_id, struct.Struct(fmt))

    def data(self, name: str, t_us: int, *values: float | int | bool) -> None:
        msg_id, st = self._topics[name]
        self._msg(b"D", struct.pack("<H", msg_id) + st.pack(int(t_us), *values))

    def log(self, level: int, t_us: int, text: str) -> None:
        self._msg(b"L", struct.pack("<BQ", level, int(t_us)) + text.encode())

    def close(self) -> None:
        self._fh.close()


class Px4Recorder:
    """Records one stub vehicle at ``rate_hz`` (PX4's default logger profile logs these topics
    at tens of Hz) on its boot clock."""

    def __init__(self, path: str | Path, vehicle_name: str, rate_hz: float = 50.0) -> None:
        self.w = ULogWriter(path, info={"sys_name": "aaal sim_stub", "ver_hw": "SITL",
                                        "vehicle_name": vehicle_name})
        self.w.topics({
            "vehicle_attitude": [("float[4]", "q")],
            "vehicle_attitude_setpoint": [("float[4]", "q_d"), ("float[3]", "thrust_body")],
            "vehicle_local_position": [("float", a) for a in ("x", "y", "z", "vx", "vy", "vz")],
            "vehicle_status": [("uint8_t", "nav_state"), ("uint8_t", "arming_state"),
                               ("bool", "failsafe")],
        })
        self.period_s = 1.0 / rate_hz
        self._t_next = 0.0
        self._status: tuple | None = None
        self._n_events = 0
        self._failsafe = False  # from an offboard loss (or another failsafe) until disarmed

    def step(self, t_s: float, sim) -> None:
        """After a physics step of ``sim`` (a :class:`~sim_stub.px4_vehicle.Px4Vehicle`) at
        its boot time ``t_s``."""
        t_us = int(t_s * 1e6)
        for ev in sim.events[self._n_events:]:
            warn = ev.kind in ("offboard_loss", "denied") or "failsafe" in ev.kind
            self._failsafe = self._failsafe or ev.kind == "offboard_loss" \
                or "failsafe" in ev.kind
            level = LOG_ERR if ev.kind == "crash" else LOG_WARNING if warn else LOG_INFO
            self.w.log(level, int(ev.t_s * 1e6),
                       f"{ev.kind}: {ev.detail}" if ev.detail else ev.kind)
        self._n_events = len(sim.events)
        if not sim.armed:
            self._failsafe = False
        status = (NAV_STATE.get(sim.mode.name, 0),
                  ARMING_STATE_ARMED if sim.armed else ARMING_STATE_DISARMED,
                  self._failsafe or sim.crashed is not None)
        if status != self._status:
            self.w.data("vehicle_status", t_us, *status)
            self._status = status
        if t_s < self._t_next:
            return
        self._t_next = t_s + self.period_s
        st = sim.state
        self.w.data("vehicle_attitude", t_us, *quat_enu_flu_to_ned_frd(st.q_wxyz))
        q_sp, thrust = sim.command
        self.w.data("vehicle_attitude_setpoint", t_us, *quat_enu_flu_to_ned_frd(q_sp),
                    0.0, 0.0, -float(thrust))
        p, v = enu_to_ned(np.asarray(st.p_enu_m)), enu_to_ned(np.asarray(st.v_enu_m_s))
        self.w.data("vehicle_local_position", t_us, *p, *v)

    def close(self) -> None:
        self.w.close()
