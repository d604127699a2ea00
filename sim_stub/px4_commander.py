"""Commander's rules that depend on the position estimate: mode requirements, the pre-arm
check of the current mode, the position-loss fallback, and the indoor inputs (EV samples, the
global origin). A mixin of :class:`sim_stub.px4_vehicle.Px4Vehicle`, pure like it: every call
takes the time.

Sources (docs/stub-vehicle.md, "Indoors"): PX4's ``ModeUtil/mode_requirements.cpp``
(multicopter), ``HealthAndArmingChecks/checks/modeCheck.cpp`` (the messages),
``failsafe/failsafe.cpp`` ``checkModeFallback`` and ``failsafe/framework.cpp`` (the fallback
chain Hold → RTL → Land → Descend → Terminate).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sim_stub.px4_estimator import GeoOrigin
from sim_stub.px4_modes import FlightMode

if TYPE_CHECKING:
    from sim_stub.px4_estimator import Ekf2Position


class Px4Commander:
    """Mixed into :class:`Px4Vehicle`, whose ``nav``, ``mode``, ``armed``, ``gps``, ``params``,
    ``statustexts``, ``_intended``, ``_pos_sp``, ``t_s``, ``_event`` and ``_enter`` it uses."""

    nav: Ekf2Position
    mode: FlightMode
    armed: bool
    gps: bool
    statustexts: list[tuple[int, str]]
    _intended: FlightMode | None

    def ev_sample(self, t_s: float, p_enu_m: np.ndarray) -> None:
        """An external-vision position received at ``t_s`` (ENU, converted at the edge)."""
        self.nav.ev_sample(t_s, p_enu_m)

    def set_gps_global_origin(self, t_s: float, origin: GeoOrigin) -> tuple[bool, str]:
        """SET_GPS_GLOBAL_ORIGIN (PX4 answers with GPS_GLOBAL_ORIGIN when taken)."""
        ok, why = self.nav.set_origin(t_s, origin)
        self._event(t_s, "origin" if ok else "denied", why or f"{origin}")
        return ok, why

    def mode_missing(self, t_s: float, mode: FlightMode) -> str | None:
        """Why ``mode`` cannot run now (commander's mode requirements), or None if it can."""
        nav = self.nav
        need_local = mode in (FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.RTL,
                              FlightMode.LAND)
        if mode is FlightMode.OFFBOARD:
            need_local = self._pos_sp is not None  # position/velocity offboard needs it
        if need_local and not nav.local_valid(t_s):
            return "No valid local position estimate"
        if mode in (FlightMode.HOLD, FlightMode.RTL) and not nav.global_valid(t_s):
            return "No valid global position estimate"
        if mode is FlightMode.RTL and nav.home is None:
            return "Home position not set"
        return None

    def _arming_check(self, t_s: float) -> str | None:
        """The first failing pre-arm check in the current mode (commander's wording)."""
        if not self.gps and int(self.params.get("COM_ARM_WO_GPS")) == 0:
            return "GPS required to arm (COM_ARM_WO_GPS = 0)"
        if self.mode in (FlightMode.LAND, FlightMode.RTL, FlightMode.DESCEND):
            return "Mode not suitable for arming"
        return self.mode_missing(t_s, self.mode)

    def _say(self, severity: int, text: str) -> None:
        """A STATUSTEXT (MAV_SEVERITY: 3 error, 4 warning, 6 info) and an event for tests."""
        self.statustexts.append((severity, text))
        self._event(self.t_s, "statustext", text)

    def _mode_fallback(self, t_s: float) -> None:
        """A mode that cannot run any more falls back (Hold → RTL → Land → Descend); when the
        intended mode can run again the vehicle returns to it (failsafe cleared)."""
        if not self.armed:
            return
        if self._intended is not None and self.mode_missing(t_s, self._intended) is None:
            back = self._intended
            self._intended = None
            self._say(6, f"Failsafe cleared: back to {back.name.title()}")
            self._enter(t_s, back, "position regained")
            return
        missing = self.mode_missing(t_s, self.mode)
        if missing is None:
            return
        for fallback in (FlightMode.RTL, FlightMode.LAND, FlightMode.DESCEND):
            if self.mode_missing(t_s, fallback) is None:
                break
        self._intended = self._intended or self.mode
        self._say(4, f"Failsafe activated: {missing}: {fallback.name.title()}")
        self._event(t_s, "failsafe", f"{self.mode.name}: {missing} → {fallback.name}")
        self._enter(t_s, fallback, missing)

