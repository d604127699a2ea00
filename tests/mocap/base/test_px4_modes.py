"""PX4's custom_mode encoding shared by the app and the stub (mocap/base/px4_modes.py)."""

from __future__ import annotations

from mocap.base.px4_modes import (
    AutoSubMode,
    MainMode,
    mode_name,
    pack_custom_mode,
    unpack_custom_mode,
)

LAND = (4 << 16) | (6 << 24)  # px4_custom_mode union: main in byte 2, sub in byte 3
OFFBOARD = 6 << 16


def test_that_px4_custom_modes_decode():
    assert mode_name(LAND) == "LAND"
    assert mode_name(OFFBOARD) == "OFFBOARD"
    assert mode_name((4 << 16) | (3 << 24)) == "HOLD"
    assert mode_name((6 << 16) | (9 << 24)) == "OFFBOARD"  # main mode alone when sub unknown
    assert mode_name((4 << 16) | (7 << 24)) == "MODE(4,7)"


def test_that_packing_and_unpacking_are_inverse():
    for main in MainMode:
        for sub in (0, *AutoSubMode):
            assert unpack_custom_mode(pack_custom_mode(main, sub)) == (main, sub)
    assert pack_custom_mode(MainMode.AUTO, AutoSubMode.LAND) == LAND
