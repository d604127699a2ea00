"""The flight's bring-up, indoors or out: link, external vision first, a local position that
agrees with the mocap, origin and home, PX4 parameters, pre-arm checks.

Indoors PX4 has no GNSS: its position comes from the mocap through external vision (EV), so EV
must flow *before* anything waits for a position (the old order — wait for MAVSDK's
``health_all_ok``, then start EV — could never finish: ``health_all_ok`` wants a global position
and a home, and PX4 has neither before it has EV and an origin; MAVSDK issues #538, #784).
What is waited for, in order, each wait naming what it still misses when it times out:

1. the MAVLink link and the autopilot;
2. EV: with ``forwarder = "bridge"`` the ODOMETRY of ``aaal ev-bridge`` seen on this link at
   ``min_rate_hz`` or better (refused otherwise: the app must not own PX4's position); with
   ``"app"`` the app's own forwarder, started here;
3. PX4's local position (LOCAL_POSITION_NED: PX4 sends it only while valid), agreeing with the
   mocap pose of the follower within ``agree_m`` and ``agree_yaw_deg``;
4. the origin set when configured (SET_GPS_GLOBAL_ORIGIN; the bridge sets it too) and PX4's
   home (HOME_POSITION);
5. the failsafe parameters (set, read back, the old values logged for ``aaal preflight
   --restore``), then PX4's pre-arm checks (SYS_STATUS PREARM_CHECK) and the battery.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from typing import TYPE_CHECKING

import numpy as np

from aaal_flight.edges.pose_sources import PoseSourceError
from aaal_flight.edges.vehicle_link import VehicleLinkError, set_gps_global_origin
from mocap.base.frames import yaw_of

if TYPE_CHECKING:
    from aaal_flight.follower.app import FlightApp

EV_TIMEOUT_S = 10.0
POSITION_TIMEOUT_S = 10.0
HOME_TIMEOUT_S = 10.0


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


class Bringup:
    """The bring-up of one :class:`FlightApp` (it owns the link, the log and the tasks)."""

    def __init__(self, app: FlightApp) -> None:
        self.app = app
        self.cfg = app.cfg
        self.link = app.link
        self.ev_sub = None  # the follower body's own mocap pose (agreement check, app forwarder)

    async def run(self) -> None:
        app, ev = self.app, self.cfg.external_vision
        app._event("connect", text=f"connecting to {self.cfg.vehicle.url}")
        await self.link.connect()
        if ev.enabled:
            await self._subscribe_own_pose()
            if ev.forwarder == "app":
                self._start_forwarder()
            await self.wait_ev_flowing()
        await self.wait_position()
        if ev.enabled:
            await self.check_agreement()
            if ev.set_origin:
                await set_gps_global_origin(self.link.system, self.link._target_sys,
                                            ev.origin_lat_deg, ev.origin_lon_deg,
                                            ev.origin_alt_m)
                app._event("origin", text=f"origin set: {ev.origin_lat_deg:.6f}, "
                                          f"{ev.origin_lon_deg:.6f}, {ev.origin_alt_m:g} m")
        await self.link.wait_until(lambda: self.link.telemetry.home_ok, HOME_TIMEOUT_S,
                                   "PX4's home position",
                                   lambda: "no HOME_POSITION"
                                   + (" after SET_GPS_GLOBAL_ORIGIN" if ev.enabled else ""))
        with contextlib.suppress(VehicleLinkError):
            # BATTERY_STATUS comes at 1 Hz or less: give it its time before the pre-flight
            # check refuses an unknown battery
            await self.link.wait_until(
                lambda: math.isfinite(self.link.telemetry.battery_frac), 3.0,
                "battery telemetry")
        before = await self.link.read_params(("COM_OF_LOSS_T", "COM_OBL_RC_ACT"))
        read = await self.link.configure_params(self.cfg.controller.vehicle.hover_thrust_norm)
        app._event("params", text="PX4 parameters set", params=read, before=before)
        await self.link.wait_healthy(need_home=True)

    # -- external vision ----------------------------------------------------------------------
    async def _subscribe_own_pose(self) -> None:
        from mocap.streams.zenoh_io import checked_subscriber, open_session
        z, ev = self.cfg.mocap.zenoh, self.cfg.external_vision
        try:
            session = await asyncio.to_thread(open_session, z)
        except Exception as exc:  # noqa: BLE001 - zenoh raises its own error types
            raise PoseSourceError(f"external vision: cannot open Zenoh: {exc}") from None
        # The same ingest checks as the carrier's pose: EKF2 must not fuse what the app refuses.
        self.ev_sub = checked_subscriber(session, keys=z.keys, bodies=[ev.body],
                                         clock=self.app.clock, cfg=self.cfg.mocap.plausibility)
        from mocap.streams.clock_sync import ClockServer
        clock_server = ClockServer(session, z.keys, clock=self.app.clock)  # docs/mocap.md
        self.app._closers.append(self.ev_sub.close)
        self.app._closers.append(clock_server.close)
        self.app._closers.append(session.close)

    def _start_forwarder(self) -> None:
        from aaal_flight.edges.external_vision import (
            ExternalVisionForwarder,
            direct_odometry_sender,
        )
        ev, app = self.cfg.external_vision, self.app
        fwd = ExternalVisionForwarder(
            self.ev_sub.latest, direct_odometry_sender(self.link.system, self.link._target_sys),
            ev, clock=app.clock, encode=None)
        app.external_vision = fwd
        app._tasks.append(asyncio.create_task(fwd.run(), name="external-vision"))
        app._event("external_vision", text=f"forwarding {ev.body!r} to PX4 at {ev.rate_hz:g} Hz")

    def ev_rate_hz(self) -> float:
        """The EV rate PX4 gets: the bridge's ODOMETRY seen on this link, or the app's own."""
        now = self.app.clock()
        if self.cfg.external_vision.forwarder == "app":
            fwd = self.app.external_vision
            return 0.0 if fwd is None else fwd.rate_hz(now)
        return self.link.telemetry.ev_rate_hz(now)

    async def wait_ev_flowing(self) -> None:
        ev = self.cfg.external_vision

        def missing() -> str:
            seen = self.latest_own_pose()
            mocap = ("no mocap pose of body " + repr(ev.body) if seen is None
                     else f"the mocap has {ev.body!r}")
            who = ("is `aaal ev-bridge` running, and does this app's link go through it?"
                   if ev.forwarder == "bridge" else "the app's forwarder sends nothing")
            return (f"external vision at {self.ev_rate_hz():.1f} Hz (want ≥ {ev.min_rate_hz:g}"
                    f" Hz); {mocap}; {who}")
        try:
            await self.link.wait_until(lambda: self.ev_rate_hz() >= ev.min_rate_hz,
                                       EV_TIMEOUT_S, "external vision to PX4", missing)
        except VehicleLinkError as exc:
            raise VehicleLinkError(f"refusing to fly: {exc}") from None
        self.app._event("ev_flowing", text=f"external vision flowing at "
                                           f"{self.ev_rate_hz():.0f} Hz ({ev.forwarder})")

    def start_own_pose_log(self):
        """The follower's own mocap pose into the flight log (:mod:`aaal_flight.log.own_pose`)
        in a mocap flight: from the external-vision subscriber when there is one, else a
        subscriber of its own on the mocap source's session. Returns the
        :class:`~aaal_flight.log.own_pose.OwnPoseLog` (its task is the app's), or None."""
        from aaal_flight.edges.pose_sources import MocapSource
        from aaal_flight.log.own_pose import OwnPoseLog
        app, body = self.app, self.cfg.external_vision.body
        if app.log is None or (isinstance(app.source, MocapSource)
                               and body == self.cfg.mocap.carrier_body):
            return None  # the carrier's samples are logged already; never twice
        try:
            sub = self.ev_sub
            if sub is None and isinstance(app.source, MocapSource):
                sub = app.source.subscribe_body(body)
            if sub is None:
                return None  # a camera flight without external vision: no mocap here
            own = OwnPoseLog(sub, body, app.log)
        except Exception as exc:  # noqa: BLE001 - only the log loses it: said, flown on
            app._event("own_pose_log", text=f"the follower's own mocap pose is not logged: "
                       f"{type(exc).__name__}: {exc}")
            return None
        app._tasks.append(asyncio.create_task(own.run(), name="own-pose-log"))
        return own

    def latest_own_pose(self):
        if self.ev_sub is None:
            return None
        return self.ev_sub.latest(self.cfg.external_vision.body, self.app.clock())

    # -- position -----------------------------------------------------------------------------
    async def wait_position(self) -> None:
        ev = self.cfg.external_vision
        hint = ("EKF2 does not fuse the external vision: check EKF2_EV_CTRL (bit 0), "
                "EKF2_HGT_REF, and that the EV is ODOMETRY in LOCAL_FRD" if ev.enabled
                else "no GPS fix?")
        await self.link.wait_until(self.link.position_fresh, POSITION_TIMEOUT_S,
                                   "PX4's local position",
                                   lambda: f"no fresh LOCAL_POSITION_NED ({hint})")

    def agreement(self) -> tuple[float, float] | None:
        """(position error m, yaw error deg) of PX4's estimate against the mocap, or None."""
        s = self.latest_own_pose()
        if s is None or not self.link.position_fresh():
            return None
        tel = self.link.telemetry
        d = float(np.linalg.norm(tel.p_enu_m - np.asarray(s.msg.p_enu_m)))
        dyaw = abs(_wrap_deg(math.degrees(yaw_of(tel.q_wxyz) - yaw_of(np.asarray(s.msg.q_wxyz)))))
        return d, dyaw

    async def check_agreement(self) -> None:
        ev = self.cfg.external_vision

        def ok() -> bool:
            a = self.agreement()
            return a is not None and a[0] <= ev.agree_m and a[1] <= ev.agree_yaw_deg

        def missing() -> str:
            a = self.agreement()
            if a is None:
                return "no mocap pose or no PX4 position to compare"
            return (f"PX4's position is {a[0] * 100:.1f} cm and {a[1]:.1f}° from the mocap "
                    f"(want ≤ {ev.agree_m * 100:g} cm, ≤ {ev.agree_yaw_deg:g}°): wrong frame, "
                    "body or EKF2_EV_DELAY?")
        await self.link.wait_until(ok, POSITION_TIMEOUT_S, "PX4's position to agree with the "
                                   "mocap", missing)
        d, dyaw = self.agreement() or (math.nan, math.nan)
        self.app._event("ev_agree", text=f"PX4 agrees with the mocap: {d * 100:.1f} cm, "
                                         f"{dyaw:.1f}°")
