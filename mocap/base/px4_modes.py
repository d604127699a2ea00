"""PX4's flight modes on MAVLink: HEARTBEAT.custom_mode and DO_SET_MODE, for the app and the stub.

PX4 packs its mode into ``custom_mode`` as ``main_mode << 16 | sub_mode << 24`` (the
``px4_custom_mode`` union of PX4's ``px4_custom_mode.h``: two reserved bytes, then main mode,
then sub mode). MAVSDK decodes the heartbeat that way and sends ``DO_SET_MODE
p1=base_mode (CUSTOM_MODE_ENABLED), p2=main, p3=sub`` to change it: ``offboard.start()`` is
p2=6, ``hold()``/``offboard.stop()`` p2=4 p3=3.
"""

from __future__ import annotations

import enum

MAV_CMD_DO_SET_MODE = 176  # common.xml

# MAV_MODE_FLAG bits of HEARTBEAT.base_mode and DO_SET_MODE's param1 (common.xml).
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128


class MainMode(enum.IntEnum):
    """PX4_CUSTOM_MAIN_MODE."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(enum.IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9


# MAVSDK's names (telemetry.flight_mode) of the (main, sub) pairs a landing meets.
MODE_NAMES: dict[tuple[int, int], str] = {
    (MainMode.OFFBOARD, 0): "OFFBOARD", (MainMode.AUTO, AutoSubMode.LOITER): "HOLD",
    (MainMode.AUTO, AutoSubMode.LAND): "LAND", (MainMode.AUTO, AutoSubMode.TAKEOFF): "TAKEOFF",
    (MainMode.AUTO, AutoSubMode.RTL): "RTL", (MainMode.AUTO, AutoSubMode.MISSION): "MISSION",
}


def pack_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of the (main, sub) pair."""
    return (int(main) << 16) | (int(sub) << 24)


def unpack_custom_mode(custom_mode: int) -> tuple[int, int]:
    """The (main, sub) pair of a HEARTBEAT.custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def mode_name(custom_mode: int) -> str:
    """MAVSDK's name of the mode (main mode alone when the sub mode is unknown), else
    ``MODE(main,sub)``."""
    main, sub = unpack_custom_mode(custom_mode)
    return MODE_NAMES.get((main, sub), MODE_NAMES.get((main, 0), f"MODE({main},{sub})"))
