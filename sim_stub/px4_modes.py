"""The flight modes the stub flies and PX4's HEARTBEAT.base_mode for each.

The encoding (``custom_mode``, main and sub modes, the MAV_MODE_FLAG bits) is shared with the
app: :mod:`mocap.base.px4_modes`.
"""

from __future__ import annotations

import enum

from mocap.base.px4_modes import (
    MAV_MODE_FLAG_AUTO_ENABLED,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_MODE_FLAG_STABILIZE_ENABLED,
    AutoSubMode,
    MainMode,
    pack_custom_mode,
    unpack_custom_mode,
)


class FlightMode(enum.Enum):
    """The modes the stub flies, each with its (main, sub) pair."""

    MANUAL = (MainMode.MANUAL, 0)
    POSCTL = (MainMode.POSCTL, 0)
    TAKEOFF = (MainMode.AUTO, AutoSubMode.TAKEOFF)
    HOLD = (MainMode.AUTO, AutoSubMode.LOITER)
    RTL = (MainMode.AUTO, AutoSubMode.RTL)
    LAND = (MainMode.AUTO, AutoSubMode.LAND)
    OFFBOARD = (MainMode.OFFBOARD, 0)
    # PX4's failsafe "Descend" (land without a position estimate: level, vertical speed only).
    # On the wire PX4 reports it as AUTO LAND (get_px4_custom_mode); the third element only
    # keeps the two apart here.
    DESCEND = (MainMode.AUTO, AutoSubMode.LAND, "descend")

    @property
    def main(self) -> int:
        return int(self.value[0])

    @property
    def sub(self) -> int:
        return int(self.value[1])


def encode_custom_mode(mode: FlightMode) -> int:
    """HEARTBEAT.custom_mode of ``mode`` (PX4's px4_custom_mode union)."""
    return pack_custom_mode(mode.main, mode.sub)


def decode_custom_mode(custom_mode: int) -> FlightMode | None:
    """Inverse of :func:`encode_custom_mode`; ``None`` for a mode the stub does not fly."""
    return mode_from_main_sub(*unpack_custom_mode(custom_mode))


def mode_from_main_sub(main: int, sub: int) -> FlightMode | None:
    """The mode a DO_SET_MODE (p2=main, p3=sub) asks for, or ``None`` if unsupported.

    Sub modes only matter in AUTO (PX4 ignores p3 otherwise).
    """
    for mode in FlightMode:
        if mode.main == main and (main != MainMode.AUTO or mode.sub == sub):
            return mode
    return None


def base_mode(mode: FlightMode, armed: bool) -> int:
    """HEARTBEAT.base_mode as PX4 fills it: custom mode enabled, the armed flag, mode flags."""
    flags = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
    if mode.main == MainMode.AUTO:
        flags |= MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
    elif mode is FlightMode.OFFBOARD:
        flags |= MAV_MODE_FLAG_GUIDED_ENABLED
    else:
        flags |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if armed:
        flags |= MAV_MODE_FLAG_SAFETY_ARMED
    return flags
