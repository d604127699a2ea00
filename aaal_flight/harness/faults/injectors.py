"""The injectors that live in the app's process or on a relay: a faulty pose source and a
carrier dragged off its trajectory."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections import deque
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from aaal_flight.core.types import TargetMeasurement
from aaal_flight.loop.messages import SourceStatus
from mocap.streams.ingest import PlausibilityCheck, PlausibilityConfig
from mocap.streams.schema import PoseMessage
from mocap.streams.tracker import PoseTracker


class FaultySource:
    """A ``PoseSource`` in front of the real one that turns into a fault when activated."""

    MODES = ("off", "stuck", "garbage", "delayed", "intermittent", "nan", "marker_lost")

    def __init__(self, inner, mode: str, clock: Callable[[], float] = time.monotonic,
                 delay_s: float = 0.2, gap_s: float = 0.25, period_s: float = 0.5,
                 garbage_m: float = 2.0, seed: int = 0,
                 plausibility: PlausibilityConfig | None = None) -> None:
        if mode not in self.MODES:
            raise ValueError(f"FaultySource mode {mode!r}, expected one of {self.MODES}")
        self.inner = inner
        self.mode = mode
        self.clock = clock
        self.delay_s, self.gap_s, self.period_s, self.garbage_m = delay_s, gap_s, period_s, \
            garbage_m
        self._rng = np.random.default_rng(seed)
        self.t_active: float | None = None
        self._frozen = SourceStatus()
        self._last: TargetMeasurement | None = None
        self._delayed: deque[TargetMeasurement] = deque()
        self._t_released: float | None = None
        self.emitted = 0
        self.rejected = 0
        # garbage meets the mocap source's real checks: its tracker (plausibility, and the
        # jump flag that makes POSE_SUSPECT), fed what the wire would carry
        self._tracker = (PoseTracker(ingest=PlausibilityCheck(plausibility),
                                     max_future_s=plausibility.max_future_s)
                         if plausibility is not None else None)
        self._seq = 0

    def activate(self, t_s: float) -> None:
        self.t_active = t_s
        self._frozen = self.inner.status()
        if self._last is not None:  # the tracker's latest: the last real sample
            self._feed(self._last.t_meas_s, self._last.p_enu_m, t_s)

    def _feed(self, t_capture_s: float, p_enu_m: np.ndarray, now_s: float) -> bool:
        """One pose through the tracker as the wire would bring it; True when accepted."""
        if self._tracker is None:
            return True
        self._seq += 1
        return self._tracker.update(PoseMessage(
            body="pad", t_capture_s=t_capture_s, p_enu_m=tuple(map(float, p_enu_m)),
            q_wxyz=(1.0, 0.0, 0.0, 0.0), seq=self._seq), now_s)

    async def start(self) -> None:
        await self.inner.start()

    async def stop(self) -> None:
        await self.inner.stop()

    def drain(self) -> list[TargetMeasurement]:
        got = self.inner.drain()
        if self.t_active is None:
            if got:
                self._last = got[-1]
            return got
        now = self.clock()
        m = self.mode
        out: list[TargetMeasurement] = []
        if m in ("off", "marker_lost"):
            out = []
        elif m == "stuck":
            if got and self._last is not None:
                out = [self._last for _ in got]  # the same sample again, same capture time
        elif m == "garbage":
            # garbage on the wire meets the mocap source's real plausibility check first
            for g in got:
                p = g.p_enu_m + self._rng.uniform(-self.garbage_m, self.garbage_m, 3)
                if self._feed(g.t_meas_s, p, now):
                    out.append(TargetMeasurement(t_meas_s=g.t_meas_s, p_enu_m=p))
                else:
                    self.rejected += 1
            if out:
                self._t_released = out[-1].t_meas_s
        elif m == "nan":
            out = [TargetMeasurement(t_meas_s=g.t_meas_s, p_enu_m=np.full(3, np.nan))
                   for g in got]
        elif m == "delayed":
            self._delayed.extend(got)
            while self._delayed and now - self._delayed[0].t_meas_s >= self.delay_s:
                out.append(self._delayed.popleft())
            if out:
                self._t_released = out[-1].t_meas_s
        elif m == "intermittent":
            phase = (now - self.t_active) % self.period_s
            out = [] if phase < self.gap_s else got
            if out:
                self._t_released = out[-1].t_meas_s
        self.emitted += len(out)
        return out

    def status(self) -> SourceStatus:
        st = self.inner.status()
        if self.t_active is None:
            return st
        m, frozen = self.mode, self._frozen
        if m in ("off", "stuck"):
            st = dataclasses.replace(st, t_pose_s=frozen.t_pose_s)
        elif m == "marker_lost":
            st = dataclasses.replace(st, t_pose_s=frozen.t_pose_s, t_marker_s=frozen.t_marker_s)
        elif m in ("delayed", "intermittent", "garbage"):
            st = dataclasses.replace(st, t_pose_s=self._t_released
                                     if self._t_released is not None else frozen.t_pose_s)
        if m == "garbage" and self._tracker is not None and hasattr(st, "mocap_suspect"):
            st = dataclasses.replace(st, mocap_suspect=st.mocap_suspect  # type: ignore[attr-defined]
                                     or self._tracker.suspect("pad", self.clock()))
        return st


class CarrierDrag:
    """Rewrites the carrier's position setpoints: an offset growing at ``speed_m_s`` along
    ``direction`` from activation, so the carrier really flies off (its own controller)."""

    def __init__(self, direction_enu: tuple[float, float] = (1.0, 0.0), speed_m_s: float = 1.0
                 ) -> None:
        self.direction = np.array(direction_enu) / np.hypot(*direction_enu)
        self.speed = speed_m_s
        self.t_active: float | None = None
        self._mav = mavlink.MAVLink(None)

    def __call__(self, m) -> bytes | None:
        if self.t_active is None or m.get_type() != "SET_POSITION_TARGET_LOCAL_NED":
            return None
        d = self.speed * (time.monotonic() - self.t_active) * self.direction  # ENU
        self._mav.srcSystem, self._mav.srcComponent = m.get_srcSystem(), m.get_srcComponent()
        self._mav.seq = m.get_seq()
        m.x += float(d[1])  # north
        m.y += float(d[0])  # east
        m.vx, m.vy = m.vx + self.speed * float(self.direction[1]), \
            m.vy + self.speed * float(self.direction[0])
        return m.pack(self._mav, force_mavlink1=False)


def spoofed_attitude(roll_deg: float = 80.0,
                     ids: tuple[tuple[int, int], ...] = ((1, 0), (7, 1))) -> list[bytes]:
    """ATTITUDE_QUATERNION packets at ``roll_deg`` (NED/FRD), one per (system, component) of
    ``ids``. The default, system 1 / component 0 and system 7 / component 1, is what the app's
    id filter must ignore; (1, 1), the autopilot's own ids, is what only the peer gate and the
    two-source KILL rule stop."""
    a = math.radians(roll_deg) / 2
    out = []
    for sysid, compid in ids:
        mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        msg = mav.attitude_quaternion_encode(int(time.monotonic() * 1000) % 2**32,
                                             math.cos(a), math.sin(a), 0.0, 0.0, 0.0, 0.0, 0.0)
        out.append(msg.pack(mav))
    return out


def inject_future_stamp(zenoh_port: int, body: str = "pad", ahead_s: float = 1e6,
                        timeout_s: float = 5.0) -> dict[str, object]:
    """One pose of ``body`` stamped ``ahead_s`` in the future, with the real publisher's id
    and next seq, from another Zenoh session on loopback (blocking; run it in a thread).

    Learns the id from the stream itself (a spoofer on the network sees it too), then sends a
    copy of the latest sample moved 1 m up with the far-future capture time."""
    import dataclasses as dc
    import threading

    from mocap.streams.schema import KeyConfig, decode, encode
    from mocap.streams.zenoh_io import loopback_config, open_session
    keys = KeyConfig()
    got: list = []
    seen = threading.Event()

    def on_sample(sample) -> None:  # noqa: ANN001 - a zenoh.Sample
        if not got:
            got.append(decode(sample.payload.to_bytes()))
            seen.set()

    session = open_session(loopback_config(listen_port=0, connect_ports=[zenoh_port]))
    try:
        sub = session.declare_subscriber(keys.pose_key(body), on_sample)
        if not seen.wait(timeout_s):
            return {"sent": 0}
        sub.undeclare()
        real = got[0]
        fake = dc.replace(real, t_capture_s=real.t_capture_s + ahead_s, seq=(real.seq + 1) % 2**32,
                          p_enu_m=(real.p_enu_m[0], real.p_enu_m[1], real.p_enu_m[2] + 1.0))
        session.put(keys.pose_key(body), encode(fake))
        return {"sent": 1, "publisher_id": real.publisher_id}
    finally:
        session.close()



def inject_spoof_drag(zenoh_port: int, body: str = "pad", ahead_s: float = 0.04,
                      drag_m_s: float = 7.9, duration_s: float = 1.5,
                      direction_enu: tuple[float, float] = (1.0, 0.0),
                      timeout_s: float = 5.0) -> dict[str, object]:
    """Republish ``body``'s pose from another Zenoh session on loopback (a dry-run peer with no
    credentials), as the reproduction of issue 18 did: each real sample copied with the real
    publisher's id and the next seq, stamped ``ahead_s`` ahead (inside both the future bound
    and the ordering tolerance) and moved ``drag_m_s`` per second along ``direction_enu`` from
    the first (7.9 m in 1 s there), for ``duration_s`` (blocking; run it in a thread)."""
    import dataclasses as dc
    import queue

    from mocap.streams.schema import KeyConfig, decode, encode
    from mocap.streams.zenoh_io import loopback_config, open_session
    keys = KeyConfig()
    real: queue.Queue = queue.Queue(maxsize=1000)

    def on_sample(sample) -> None:  # noqa: ANN001 - a zenoh.Sample
        with contextlib.suppress(Exception):
            msg = decode(sample.payload.to_bytes())
            if msg.t_capture_s not in sent_stamps:  # not one of our copies
                real.put_nowait(msg)

    d = np.array(direction_enu, dtype=float) / math.hypot(*direction_enu)
    session = open_session(loopback_config(listen_port=0, connect_ports=[zenoh_port]))
    sent, t0 = 0, None
    sent_stamps: set[float] = set()
    publisher = None
    try:
        sub = session.declare_subscriber(keys.pose_key(body), on_sample)
        t_wait = time.monotonic() + timeout_s
        while True:
            now = time.monotonic()
            if t0 is not None and now - t0 > duration_s:
                break
            if t0 is None and now > t_wait:
                break
            try:
                msg = real.get(timeout=0.1)
            except queue.Empty:
                continue
            if t0 is None:
                t0, publisher = now, msg.publisher_id
            if msg.publisher_id != publisher:
                continue
            off = drag_m_s * (now - t0) * d
            v = msg.v_enu_m_s
            fake = dc.replace(
                msg, t_capture_s=msg.t_capture_s + ahead_s, seq=(msg.seq + 1) % 2**32,
                p_enu_m=(msg.p_enu_m[0] + off[0], msg.p_enu_m[1] + off[1], msg.p_enu_m[2]),
                v_enu_m_s=None if v is None else (v[0] + drag_m_s * d[0],
                                                  v[1] + drag_m_s * d[1], v[2]))
            sent_stamps.add(fake.t_capture_s)
            session.put(keys.pose_key(body), encode(fake))
            sent += 1
        sub.undeclare()
        return {"sent": sent, "publisher_id": publisher,
                "dragged_m": 0.0 if t0 is None else drag_m_s * (time.monotonic() - t0)}
    finally:
        session.close()
