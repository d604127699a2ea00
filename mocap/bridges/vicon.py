"""Vicon DataStream → Zenoh bridge, through Vicon's SDK binding ``pyvicon-datastream``.

    aaal mocap-bridge vicon vicon.toml     # [vicon] host, subjects; [zenoh]; extra "vicon"

The SDK client is used through the small interface :class:`ViconClient` (the methods of
``pyvicon_datastream.PyViconDatastream`` that this bridge calls), so the bridge is tested here
against a stand-in for the Vicon system, which cannot exist on this machine. What was and was
not run is in docs/mocap.md ("Vicon").

Per frame (ServerPush, axis mapping Forward/Left/Up, i.e. Z-up): for each subject, its root
segment's global translation (mm → m) and quaternion. The SDK returns no translation or
rotation for an occluded segment: such a subject is not published and is counted
(``occluded_no_pose``). Capture time: receive time minus ``get_latency_total()`` (s) when it
is plausible. Frame-number gaps count as dropped frames.

Quaternion order: the binding documents ``get_segment_global_quaternion`` as ``(w, x, y,
z)``, while Vicon's C++ SDK returns ``(x, y, z, w)``; ``quaternion_order`` says which, and
docs/mocap.md says how to check it on an arena (a subject yawed +90°).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from mocap.base.tomlconf import bounds, positive
from mocap.bridges.status import StatusBook
from mocap.streams.clock_sync import ClockConfig, ClockSync, offset_source
from mocap.streams.schema import PoseMessage, check_body_name
from mocap.streams.zenoh_io import ZenohConfig


class ViconClient(Protocol):
    """What the bridge needs of ``pyvicon_datastream.PyViconDatastream``."""

    def connect(self, host: str) -> Any: ...
    def is_connected(self) -> bool: ...
    def enable_segment_data(self) -> Any: ...
    def get_frame(self) -> Any: ...
    def get_frame_number(self) -> int: ...
    def get_latency_total(self) -> float: ...
    def get_subject_count(self) -> int: ...
    def get_subject_name(self, index: int) -> str: ...
    def get_subject_root_segment_name(self, subject: str) -> str: ...
    def get_segment_global_translation(self, subject: str, segment: str
                                       ) -> Sequence[float] | None: ...
    def get_segment_global_quaternion(self, subject: str, segment: str
                                      ) -> Sequence[float] | None: ...


@dataclass(frozen=True)
class ViconConfig:
    """``[vicon]``: the DataStream server and which subjects feed which bodies."""

    host: str = "127.0.0.1:801"
    subjects: tuple[tuple[str, str], ...] = ()   # (Vicon subject, body); empty: all, same name
    only_listed: bool = False
    quaternion_order: Literal["wxyz", "xyzw"] = "wxyz"
    max_latency_s: float = field(default=0.5, metadata=positive())
    reconnect_s: float = field(default=1.0, metadata=positive())
    poll_timeout_s: float = field(default=0.1, metadata=bounds(0.0, 5.0))

    def __post_init__(self) -> None:
        for _, body in self.subjects:
            check_body_name(body)
        subjects, bodies = [s for s, _ in self.subjects], [b for _, b in self.subjects]
        if len(set(subjects)) != len(subjects) or len(set(bodies)) != len(bodies):
            raise ValueError(f"subjects {list(self.subjects)!r}: each subject and each body "
                             "at most once")


class ViconBridge:
    """One SDK client, polled frame by frame (time from ``clock``)."""

    def __init__(self, client: ViconClient, cfg: ViconConfig,
                 publish: Callable[[PoseMessage], PoseMessage], book: StatusBook, *,
                 clock: Callable[[], float] = time.monotonic,
                 clock_offset_s: Callable[[], float | None] = lambda: 0.0) -> None:
        self.client, self.cfg, self.book, self.clock = client, cfg, book, clock
        self._offset = clock_offset_s
        self._publish = publish
        self._names = dict(cfg.subjects)
        self._taken = set(self._names.values())
        self._last_frame: int | None = None
        self._last_connect = -1e18
        self.frames = 0
        self.published = 0

    def _ok(self, result: Any) -> bool:
        # The binding answers a Result enum (Success) or a bool; anything else is a failure.
        name = getattr(result, "name", None)
        return result is True or name == "Success"

    def step(self) -> None:
        now = self.clock()
        if not self.client.is_connected():
            if now - self._last_connect < self.cfg.reconnect_s:
                time.sleep(self.cfg.poll_timeout_s)
                return
            self._last_connect = now
            self.book.set_state("connecting", self.cfg.host)
            if not self._ok(self.client.connect(self.cfg.host)):
                self.book.count("connect_failed")
                return
            self.client.enable_segment_data()
            self.book.set_state("streaming", self.cfg.host)
        if not self._ok(self.client.get_frame()):
            self.book.count("no_frame")
            return
        t_rx = self.clock()
        self.frames += 1
        n = int(self.client.get_frame_number())
        if self._last_frame is not None:
            if n <= self._last_frame:
                self.book.count("out_of_order_frame")
                return
            if n - self._last_frame > 1:
                self.book.dropped(n - self._last_frame - 1)
        self._last_frame = n
        lat = float(self.client.get_latency_total())
        t_cap = t_rx - lat if 0.0 <= lat <= self.cfg.max_latency_s else t_rx
        if t_cap == t_rx and lat != 0.0:
            self.book.count("implausible_latency")
        offset = self._offset()
        if offset is None:  # a bridge off the app's computer, not synced yet
            self.book.count("clock_unsynced")
            return
        t_cap, t_rx = t_cap + offset, t_rx + offset
        for i in range(int(self.client.get_subject_count())):
            self._subject(str(self.client.get_subject_name(i)), t_cap, t_rx)

    def _subject(self, subject: str, t_cap: float, t_rx: float) -> None:
        if self.cfg.only_listed and subject not in self._names:
            return
        body = self._names.get(subject, subject)
        if subject not in self._names and body in self._taken:
            self.book.count("duplicate_name", body=body)  # would interleave with a listed one
            return
        seg = self.client.get_subject_root_segment_name(subject)
        p_mm = self.client.get_segment_global_translation(subject, seg)
        q = self.client.get_segment_global_quaternion(subject, seg)
        if p_mm is None or q is None:
            self.book.count("occluded_no_pose", body=body)
            return
        q = tuple(float(c) for c in q)
        if len(q) != 4 or len(p_mm) != 3:
            self.book.count("bad_pose", body=body)
            return
        q_wxyz = q if self.cfg.quaternion_order == "wxyz" else (q[3], q[0], q[1], q[2])
        n = math.sqrt(sum(c * c for c in q_wxyz))
        try:
            if not n > 1e-6:
                raise ValueError("zero quaternion")
            msg = PoseMessage(body=body, t_capture_s=t_cap,
                              p_enu_m=tuple(float(c) / 1000.0 for c in p_mm),  # type: ignore[arg-type]
                              q_wxyz=tuple(c / n for c in q_wxyz))  # type: ignore[arg-type]
        except ValueError:
            self.book.count("bad_pose", body=body)
            return
        out = self._publish(msg)
        self.published += 1
        self.book.published(out.body, out.publisher_id, out.t_capture_s, t_rx)


def sdk_client() -> ViconClient:
    """Vicon's client from the ``vicon`` extra (ImportError naming the extra if absent)."""
    try:
        import pyvicon_datastream as pv  # type: ignore[import-not-found]
    except ImportError as exc:
        raise ImportError("the Vicon bridge needs Vicon's SDK binding: "
                          "pip install 'aaal[vicon]' (pyvicon-datastream builds the SDK "
                          "from source)") from exc
    return pv.PyViconDatastream()  # type: ignore[no-any-return]


@dataclass(frozen=True)
class ViconBridgeConfig:
    """``vicon.toml``: ``[vicon]``, ``[zenoh]``, and the bridge's name in the status."""

    vicon: ViconConfig = field(default_factory=ViconConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    bridge_name: str = "vicon"
    status_period_s: float = field(default=1.0, metadata=positive())


def run_vicon_bridge(cfg: ViconBridgeConfig, *, seconds: float | None = None,
                     on_status: Callable[[Any], None] | None = None,
                     client: ViconClient | None = None,
                     clock: Callable[[], float] = time.monotonic) -> dict[str, Any]:
    """Run until ``seconds`` pass (or Ctrl-C); return the counts."""
    from mocap.bridges.status import StatusPublisher, StatusTicker
    from mocap.streams.zenoh_io import PosePublisher, open_session

    client = client if client is not None else sdk_client()
    session = open_session(cfg.zenoh)
    book = StatusBook(cfg.bridge_name, "vicon")
    ticker = StatusTicker(book, StatusPublisher(session, cfg.bridge_name, cfg.zenoh.keys),
                          cfg.status_period_s, on_status)
    pubs: dict[str, PosePublisher] = {}

    def publish(msg: PoseMessage) -> PoseMessage:
        if msg.body not in pubs:
            pubs[msg.body] = PosePublisher(session, msg.body, keys=cfg.zenoh.keys)
        return pubs[msg.body].publish_message(msg)

    sync = ClockSync(session, cfg.clock, cfg.zenoh.keys) if cfg.clock.mode == "sync" else None
    bridge = ViconBridge(client, cfg.vicon, publish, book, clock=clock,
                         clock_offset_s=offset_source(sync, book))
    end = None if seconds is None else clock() + seconds
    try:
        while end is None or clock() < end:
            bridge.step()
            ticker.tick(clock())
    except KeyboardInterrupt:
        pass
    finally:
        if sync is not None:
            sync.close()
        ticker.final(clock())
        time.sleep(0.05)
        session.close()
    return {"frames": bridge.frames, "published": bridge.published,
            "counters": book.counters()}
