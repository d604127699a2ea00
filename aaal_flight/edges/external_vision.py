"""PX4 external vision: the follower's own mocap pose forwarded as MAVLink ODOMETRY.

Arenas without GNSS fly PX4 on mocap (``EKF2_EV_CTRL``): the companion sends the vehicle's pose
at 30–50 Hz as ODOMETRY with ``frame_id = MAV_FRAME_LOCAL_FRD``, ``child_frame_id =
MAV_FRAME_BODY_FRD`` and ``estimator_type = MAV_ESTIMATOR_TYPE_VISION``, sent raw through
MAVSDK's MavlinkDirect (:func:`direct_odometry_sender`). Only that shape reaches EKF2: PX4's
``mavlink_receiver`` drops ODOMETRY in any frame but LOCAL_NED/LOCAL_FRD ("Local frame not
supported") and routes a MOCAP estimator type to ``vehicle_mocap_odometry``, which EKF2 does
not read; MAVSDK's Mocap plugin ``set_odometry`` with its ``MOCAP_NED`` frame was therefore never
fused (found against the indoor stub, docs/stub-vehicle.md "Indoors"). :func:`to_mavsdk` is kept
for tools that want the plugin. Conversion is the one place ENU/FLU meets NED/FRD here, and goes
through :mod:`mocap.base.frames`:

* position ``p_ned = enu_to_ned(p_enu)``;
* attitude ``q_ned_frd = quat_enu_flu_to_ned_frd(q_enu_flu)``;
* velocity, expressed in the child (body FRD) frame as MAVLink ODOMETRY requires:
  ``v_frd = R(q_ned_frd)ᵀ enu_to_ned(v_enu)``; NaN when the source has no velocity;
* time: the capture time in µs of the monotonic clock, which is MAVSDK's ``SystemTimePoint``
  (steady clock); MAVSDK shifts it onto the autopilot's clock.

The forwarder sends only new, fresh, un-occluded samples: a stale pose must not reach EKF2 as
if it were current (PX4 rejects by delay only up to ``EKF2_EV_DELAY``), nor one stamped after
the local clock (a negative age would reach PX4 as a measurement from its future). Its samples
come through the same ingest checks as the carrier's pose
(:func:`mocap.streams.zenoh_io.checked_subscriber`): jumps, flips and far-future stamps never
reach EKF2.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from mocap.base.frames import enu_to_ned, quat_enu_flu_to_ned_frd, quat_to_rotmat
from mocap.base.tomlconf import bounds, positive
from mocap.streams.schema import PoseMessage
from mocap.streams.tracker import LatestSample

# Indices of the diagonal in MAVLink's 21-element upper-triangular 6x6 covariance.
_COV_DIAG = (0, 6, 11, 15, 18, 20)


@dataclass(frozen=True)
class EvBridgeConfig:
    """``aaal ev-bridge``: the process that owns PX4's link and feeds it the mocap
    (``[external_vision.bridge]``; docs/arena.md). It routes every other MAVLink user (the
    flight app, QGroundControl) through itself with MAVSDK's message forwarding, so the app can
    start, exit or die while PX4 keeps its position."""

    px4_url: str = "serial:///dev/ttyTHS1:921600"   # PX4's TELEM2 on the companion
    # where the app (and QGC) listen: the app's [vehicle] url is udpin on the same port
    forward_urls: tuple[str, ...] = ("udpout://127.0.0.1:14540",)
    component_id: int = field(default=197, metadata=bounds(1, 254))  # MAV_COMP_ID_VIO
    connect_timeout_s: float = field(default=30.0, metadata=positive())
    # the bridge sets the origin itself (once PX4's local position is valid), so PX4 has a home
    # whether or not the app ever runs
    set_origin: bool = True
    # a px4_url listening on every interface (udpin://0.0.0.0) is refused unless this is set
    listen_any_interface: bool = False

    def __post_init__(self) -> None:
        from aaal_flight.edges.vehicle_config import check_listener
        check_listener("px4_url", self.px4_url, self.listen_any_interface)


@dataclass(frozen=True)
class ExternalVisionConfig:
    """PX4's position from the mocap (``[external_vision]`` of a flight config; arenas whose
    PX4 fuses mocap through EKF2_EV_CTRL turn it on).

    ``forwarder``: ``"bridge"`` (the arena's way) — ``aaal ev-bridge`` sends the EV and the app
    only checks it flows (refusing to start otherwise); ``"app"`` — the flight app forwards it
    itself, started before anything waits for a position (PX4 loses it when the app exits)."""

    enabled: bool = False
    body: str = "follower"
    rate_hz: float = field(default=40.0, metadata=bounds(30.0, 50.0))
    max_age_s: float = field(default=0.1, metadata=positive())
    position_std_m: float = field(default=0.005, metadata=positive())
    attitude_std_rad: float = field(default=0.01, metadata=positive())
    forwarder: Literal["bridge", "app"] = "app"
    # the EV rate the app wants to see before it flies (PX4 wants 30-50 Hz)
    min_rate_hz: float = field(default=25.0, metadata=bounds(1.0, 100.0))
    # PX4's local position must agree with the mocap pose of ``body`` this well before a flight
    agree_m: float = field(default=0.05, metadata=positive())
    agree_yaw_deg: float = field(default=3.0, metadata=positive())
    # the global origin given to PX4 (SET_GPS_GLOBAL_ORIGIN) so that it has a global position
    # and a home indoors (Hold needs them); the arena's location
    set_origin: bool = True
    origin_lat_deg: float = field(default=47.397742, metadata=bounds(-90.0, 90.0))
    origin_lon_deg: float = field(default=8.545594, metadata=bounds(-180.0, 180.0))
    origin_alt_m: float = 488.0
    bridge: EvBridgeConfig = field(default_factory=EvBridgeConfig)


@dataclass(frozen=True)
class OdometryNedFrd:
    """One ODOMETRY's worth of data, already in PX4's frames."""

    time_usec: int
    p_ned_m: np.ndarray
    q_ned_frd_wxyz: np.ndarray
    v_frd_m_s: np.ndarray          # NaN components when unknown
    pose_covariance: tuple[float, ...]  # 21 elements
    quality_percent: int


def odometry_from_pose(msg: PoseMessage, cfg: ExternalVisionConfig) -> OdometryNedFrd:
    """Convert one mocap pose (ENU, q body FLU → world ENU, scalar-first) to ODOMETRY fields."""
    q_ned_frd = quat_enu_flu_to_ned_frd(np.asarray(msg.q_wxyz, dtype=float))
    if msg.v_enu_m_s is None:
        v_frd = np.full(3, math.nan)
    else:
        v_frd = quat_to_rotmat(q_ned_frd).T @ enu_to_ned(np.asarray(msg.v_enu_m_s))
    cov = [0.0] * 21
    for i, idx in enumerate(_COV_DIAG):
        std = cfg.position_std_m if i < 3 else cfg.attitude_std_rad
        cov[idx] = std * std
    return OdometryNedFrd(
        time_usec=int(round(msg.t_capture_s * 1e6)), p_ned_m=enu_to_ned(np.asarray(msg.p_enu_m)),
        q_ned_frd_wxyz=q_ned_frd, v_frd_m_s=v_frd, pose_covariance=tuple(cov),
        quality_percent=int(round(100 * msg.quality)))


def to_mavsdk(o: OdometryNedFrd):  # -> mavsdk Odometry (imported lazily: an edge type)
    """The MAVSDK ``Mocap.Odometry`` of ``o`` (frame MOCAP_NED, child BODY_FRD)."""
    from mavsdk.asyncio.plugins.mocap import (
        AngularVelocityBody,
        Covariance,
        Odometry,
        PositionBody,
        Quaternion,
        SpeedBody,
    )

    w, x, y, z = (float(c) for c in o.q_ned_frd_wxyz)
    return Odometry(
        time_usec=o.time_usec, frame_id=Odometry.MavFrame.MOCAP_NED,
        position_body=PositionBody(*(float(c) for c in o.p_ned_m)),
        q=Quaternion(w, x, y, z), speed_body=SpeedBody(*(float(c) for c in o.v_frd_m_s)),
        angular_velocity_body=AngularVelocityBody(math.nan, math.nan, math.nan),
        pose_covariance=Covariance(list(o.pose_covariance)),
        velocity_covariance=Covariance([math.nan]),
        quality_percent=o.quality_percent)


# MAVLink enum values used here (common.xml)
MAV_FRAME_LOCAL_FRD = 20
MAV_FRAME_BODY_FRD = 12
MAV_ESTIMATOR_TYPE_VISION = 2


def odometry_fields(o: OdometryNedFrd) -> dict:
    """The MAVLink ODOMETRY fields of ``o`` in the shape EKF2 fuses (LOCAL_FRD, VISION)."""
    nan = math.nan
    return {
        "time_usec": o.time_usec, "frame_id": MAV_FRAME_LOCAL_FRD,
        "child_frame_id": MAV_FRAME_BODY_FRD,
        "x": float(o.p_ned_m[0]), "y": float(o.p_ned_m[1]), "z": float(o.p_ned_m[2]),
        "q": [float(c) for c in o.q_ned_frd_wxyz],
        "vx": float(o.v_frd_m_s[0]), "vy": float(o.v_frd_m_s[1]), "vz": float(o.v_frd_m_s[2]),
        "rollspeed": nan, "pitchspeed": nan, "yawspeed": nan,
        "pose_covariance": [float(c) for c in o.pose_covariance],
        "velocity_covariance": [nan] + [0.0] * 20,
        "reset_counter": 0, "estimator_type": MAV_ESTIMATOR_TYPE_VISION,
        "quality": int(o.quality_percent)}


def direct_odometry_sender(system, target_system: int) -> Callable[[OdometryNedFrd], object]:
    """A ``send`` for :class:`ExternalVisionForwarder`: ODOMETRY through MAVSDK's MavlinkDirect
    (non-blocking enqueue, as the attitude setpoints go)."""
    import json

    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
    from mavsdk.plugins.mavlink_direct import MavlinkMessage
    direct = MavlinkDirectAsync(system)

    async def send(o: OdometryNedFrd) -> None:
        fields = odometry_fields(o)
        msg = MavlinkMessage(message_name="ODOMETRY", target_system_id=target_system,
                             target_component_id=1,
                             fields_json=json.dumps(fields).replace("NaN", "null"))
        direct._plugin.send_message(msg)
    return send


@dataclass
class ForwarderCounters:
    sent: int = 0
    stale: int = 0       # latest sample older than max_age_s at a tick
    occluded: int = 0
    no_data: int = 0     # ticks with no sample yet, or none newer than the last sent
    future: int = 0      # latest sample stamped after the local clock (negative age)
    errors: int = 0      # MAVSDK refused or failed to send
    last_error: str = ""


class ExternalVisionForwarder:
    """Sends the newest fresh pose of ``cfg.body`` at ``cfg.rate_hz`` through ``send``.

    ``latest(body, now_s)`` is :meth:`mocap.streams.zenoh_io.PoseSubscriber.latest` (or anything
    with
    that shape); ``send`` is ``MocapAsync(system).set_odometry``.
    """

    def __init__(self, latest: Callable[[str, float], LatestSample | None],
                 send: Callable[[object], object], cfg: ExternalVisionConfig | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 encode: Callable[[OdometryNedFrd], object] | None = to_mavsdk,
                 on_sent: Callable[[PoseMessage], None] | None = None) -> None:
        """``encode`` turns each :class:`OdometryNedFrd` into what ``send`` takes (the MAVSDK
        plugin type by default; ``None`` hands it over as is, for
        :func:`direct_odometry_sender`). ``on_sent`` is told each mocap sample once it went to
        PX4 (``aaal ev-bridge``'s live view); it must not raise (counted as ``errors`` if it
        does, the sample counts as sent)."""
        self.cfg = cfg or ExternalVisionConfig()
        self._on_sent = on_sent
        self._due_msg: PoseMessage | None = None  # the sample of the last due() ODOMETRY
        self._encode = encode
        self._latest = latest
        self._send = send
        self._clock = clock
        self._last_sent: tuple[int, int, float] | None = None
        self.counters = ForwarderCounters()
        self._sent_at: deque[float] = deque(maxlen=400)

    def rate_hz(self, now_s: float, window_s: float = 1.0) -> float:
        """Samples sent per second over the last ``window_s``."""
        return sum(1 for t in self._sent_at if now_s - t <= window_s) / window_s

    def due(self, now_s: float) -> OdometryNedFrd | None:
        """The ODOMETRY to send at ``now_s``, or None (counted by reason)."""
        s = self._latest(self.cfg.body, now_s)
        c = self.counters
        if s is None:
            c.no_data += 1
            return None
        key = (s.msg.publisher_id, s.msg.seq, s.msg.t_capture_s)
        if key == self._last_sent:
            c.no_data += 1
            return None
        if s.msg.occluded:
            c.occluded += 1
            return None
        if s.age_s > self.cfg.max_age_s:
            c.stale += 1
            return None
        if s.age_s < 0.0:
            c.future += 1
            return None
        self._last_sent = key
        self._due_msg = s.msg
        return odometry_from_pose(s.msg, self.cfg)

    async def run(self, duration_s: float | None = None) -> ForwarderCounters:
        """Forward on a fixed schedule until cancelled (or for ``duration_s``)."""
        period = 1.0 / self.cfg.rate_hz
        t0 = self._clock()
        k = 0
        while duration_s is None or self._clock() - t0 < duration_s:
            o = self.due(self._clock())
            if o is not None:
                try:
                    await self._send(o if self._encode is None else self._encode(o))
                    self.counters.sent += 1
                    self._sent_at.append(self._clock())
                    if self._on_sent is not None and self._due_msg is not None:
                        self._on_sent(self._due_msg)
                except Exception as exc:  # MocapError or a closed link: count, keep going
                    self.counters.errors += 1
                    self.counters.last_error = repr(exc)
            k += 1
            # Absolute schedule: a slow send does not stretch the period.
            await asyncio.sleep(max(0.0, t0 + k * period - self._clock()))
        return self.counters
