"""The PX4 parameters the stub knows: declared once with type, default, unit and bounds.

Only the parameters the app reads or sets, and those the stub's own rules use
(failsafe, takeoff, landing, position controller gains). Values go over the wire with PX4's
byte-wise encoding: an INT32's four bytes are sent as the bytes of PARAM_VALUE.param_value.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (≤ 16 chars), MAVLink type, default and closed bounds."""

    name: str
    type: int
    default: float
    lo: float
    hi: float
    unit: str = ""
    doc: str = ""


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("COM_OF_LOSS_T", MAV_PARAM_TYPE_REAL32, 1.0, 0.0, 60.0, "s",
              "offboard setpoints older than this are a loss"),
    ParamSpec("COM_OBL_RC_ACT", MAV_PARAM_TYPE_INT32, 0, 0, 7, "",
              "offboard-loss action: 0 pos,1 alt,2 manual,5 hold (all hold here), 3 RTL, "
              "4 land, 6 terminate, 7 disarm"),
    ParamSpec("COM_DISARM_LAND", MAV_PARAM_TYPE_REAL32, 2.0, -1.0, 20.0, "s",
              "auto-disarm delay after landing (<0 off)"),
    ParamSpec("COM_DISARM_PRFLT", MAV_PARAM_TYPE_REAL32, 10.0, -1.0, 20.0, "s",
              "auto-disarm if armed and no takeoff (<0 off)"),
    ParamSpec("COM_RC_IN_MODE", MAV_PARAM_TYPE_INT32, 4, 0, 4, "", "4: no RC checks"),
    ParamSpec("NAV_DLL_ACT", MAV_PARAM_TYPE_INT32, 0, 0, 6, "", "data-link loss action (unused)"),
    ParamSpec("MPC_THR_HOVER", MAV_PARAM_TYPE_REAL32, 0.5, 0.1, 0.8, "norm", "hover thrust"),
    ParamSpec("MPC_THR_MIN", MAV_PARAM_TYPE_REAL32, 0.12, 0.05, 0.5, "norm", ""),
    ParamSpec("MPC_THR_MAX", MAV_PARAM_TYPE_REAL32, 1.0, 0.0, 1.0, "norm", ""),
    ParamSpec("MPC_TILTMAX_AIR", MAV_PARAM_TYPE_REAL32, 45.0, 20.0, 89.0, "deg", ""),
    ParamSpec("MPC_XY_P", MAV_PARAM_TYPE_REAL32, 0.95, 0.0, 2.0, "1/s", ""),
    ParamSpec("MPC_Z_P", MAV_PARAM_TYPE_REAL32, 1.0, 0.0, 2.0, "1/s", ""),
    ParamSpec("MPC_XY_VEL_P_ACC", MAV_PARAM_TYPE_REAL32, 1.8, 1.2, 5.0, "1/s", ""),
    ParamSpec("MPC_XY_VEL_I_ACC", MAV_PARAM_TYPE_REAL32, 0.4, 0.0, 60.0, "1/s2", ""),
    ParamSpec("MPC_Z_VEL_P_ACC", MAV_PARAM_TYPE_REAL32, 4.0, 2.0, 15.0, "1/s", ""),
    ParamSpec("MPC_Z_VEL_I_ACC", MAV_PARAM_TYPE_REAL32, 2.0, 0.2, 3.0, "1/s2", ""),
    ParamSpec("MPC_XY_VEL_MAX", MAV_PARAM_TYPE_REAL32, 12.0, 0.0, 20.0, "m/s", ""),
    ParamSpec("MPC_Z_VEL_MAX_UP", MAV_PARAM_TYPE_REAL32, 3.0, 0.5, 8.0, "m/s", ""),
    ParamSpec("MPC_Z_VEL_MAX_DN", MAV_PARAM_TYPE_REAL32, 1.5, 0.5, 4.0, "m/s", ""),
    ParamSpec("MPC_ACC_HOR", MAV_PARAM_TYPE_REAL32, 3.0, 2.0, 15.0, "m/s2", ""),
    ParamSpec("MPC_LAND_SPEED", MAV_PARAM_TYPE_REAL32, 0.7, 0.3, 4.0, "m/s", ""),
    ParamSpec("MPC_TKO_SPEED", MAV_PARAM_TYPE_REAL32, 1.5, 1.0, 5.0, "m/s", ""),
    ParamSpec("MIS_TAKEOFF_ALT", MAV_PARAM_TYPE_REAL32, 2.5, 0.0, 80.0, "m", ""),
    ParamSpec("EKF2_EV_CTRL", MAV_PARAM_TYPE_INT32, 0, 0, 15, "",
              "external vision aiding bits: 1 hpos, 2 vpos, 4 vel, 8 yaw"),
    ParamSpec("EKF2_HGT_REF", MAV_PARAM_TYPE_INT32, 1, 0, 3, "", "height reference: 3 vision"),
    ParamSpec("EKF2_EV_DELAY", MAV_PARAM_TYPE_REAL32, 0.0, 0.0, 300.0, "ms", ""),
    ParamSpec("EKF2_GPS_CTRL", MAV_PARAM_TYPE_INT32, 7, 0, 15, "", ""),
    ParamSpec("EKF2_MAG_TYPE", MAV_PARAM_TYPE_INT32, 0, 0, 6, "", ""),
    ParamSpec("MAV_SYS_ID", MAV_PARAM_TYPE_INT32, 1, 1, 250, "", "this vehicle's system id"),
    ParamSpec("BAT1_N_CELLS", MAV_PARAM_TYPE_INT32, 4, 1, 16, "", ""),
    ParamSpec("BAT_CRIT_THR", MAV_PARAM_TYPE_REAL32, 0.07, 0.05, 0.5, "norm", ""),
)


# Indoors (issue 16): what EKF2 and commander need to fly on external vision without GNSS.
# Kept in its own block (values and bounds from PX4's ekf2/commander parameter YAML).
_INDOOR_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("EKF2_NOAID_TOUT", MAV_PARAM_TYPE_INT32, 5_000_000, 500_000, 10_000_000, "us",
              "dead-reckoning time after which the horizontal position is no longer valid"),
    ParamSpec("COM_ARM_WO_GPS", MAV_PARAM_TYPE_INT32, 1, 0, 1, "",
              "1: arming allowed without GPS; 0: GPS required (refused indoors)"),
    ParamSpec("COM_RCL_EXCEPT", MAV_PARAM_TYPE_INT32, 0, 0, 31, "",
              "RC-loss failsafe exceptions: bit 0 mission, 1 hold, 2 offboard"),
)
PARAMS = (*PARAMS, *_INDOOR_PARAMS)


def _px4_control_specs() -> tuple[ParamSpec, ...]:
    """PX4's attitude/rate controller and thrust-curve parameters, declared once in the plant
    (:class:`sim_stub.px4_control.Px4Gains`: PX4's names, defaults and bounds)."""
    import dataclasses

    from sim_stub.px4_control import PX4_PARAM_FIELDS, Px4Gains

    fields = {f.name: f for f in dataclasses.fields(Px4Gains)}
    out = []
    for name, (attr, unit, doc) in PX4_PARAM_FIELDS.items():
        f = fields[attr]
        out.append(ParamSpec(name, MAV_PARAM_TYPE_REAL32, float(f.default), f.metadata["lo"],
                             f.metadata["hi"], unit, doc))
    return tuple(out)


# Their own block, after the vehicle's rules: served and settable like the others.
PARAMS = PARAMS + _px4_control_specs()


class ParamError(KeyError):
    """Unknown parameter name or index."""


def encode_value(spec: ParamSpec, value: float) -> float:
    """PARAM_VALUE.param_value of ``value``: bytes of an int32 for INT32 (PX4 byte-wise)."""
    if spec.type == MAV_PARAM_TYPE_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(spec: ParamSpec, wire: float) -> float:
    """The value a PARAM_SET carries (inverse of :func:`encode_value`)."""
    if spec.type == MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


class ParamStore:
    """Current values by name, in declaration order (the index MAVLink uses)."""

    def __init__(self, specs: tuple[ParamSpec, ...] = PARAMS,
                 overrides: dict[str, float] | None = None) -> None:
        self._specs = {s.name: s for s in specs}
        self._order = [s.name for s in specs]
        self._values = {s.name: float(s.default) for s in specs}
        self.sets: list[tuple[str, float]] = []  # every accepted PARAM_SET, for tests
        self.version = 0  # counts accepted sets: users re-read what they derived on a change
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(self._order)

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def spec(self, name: str) -> ParamSpec:
        try:
            return self._specs[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name!r}") from None

    def index(self, name: str) -> int:
        self.spec(name)
        return self._order.index(name)

    def name_at(self, index: int) -> str:
        if not 0 <= index < len(self._order):
            raise ParamError(f"parameter index {index} outside 0..{len(self._order) - 1}")
        return self._order[index]

    def get(self, name: str) -> float:
        self.spec(name)
        return self._values[name]

    def set(self, name: str, value: float) -> float:
        """Set ``name``; refuses a non-finite or out-of-bounds value with ``ValueError``."""
        spec = self.spec(name)
        v = float(value)
        if spec.type == MAV_PARAM_TYPE_INT32:
            v = float(round(v))
        if not math.isfinite(v) or not spec.lo <= v <= spec.hi:
            raise ValueError(f"{name}={value!r} outside [{spec.lo}, {spec.hi}]")
        self._values[name] = v
        self.sets.append((name, v))
        self.version += 1
        return v
