"""OptiTrack NatNet → Zenoh bridge: ``python -m mocap.bridges.natnet --config natnet.toml``.

Three ways to meet Motive (``[natnet]``):

* **unicast** (``server_address`` set, ``multicast_group = ""``): NAT_CONNECT from one socket
  to Motive's command port; Motive answers NAT_SERVERINFO and streams frames back to that
  socket while the client sends NAT_KEEPALIVE every ``keepalive_s``.
* **multicast with a command channel** (``server_address`` and ``multicast_group`` set):
  NAT_CONNECT and model-definition requests on the command port, frames from the group.
* **passive multicast** (``server_address = ""``): frames from the group only; the stream's
  version must be given (``natnet_version`` / ``--natnet-version``), names come from the
  config only. With ``multicast_group = ""`` too it is a plain UDP listener on
  ``bind_address:data_port`` (behind a relay, or in tests).

The stream version comes from NAT_SERVERINFO when there is a command channel. Rigid-body
names come from the model definitions (NAT_REQUEST_MODELDEF after connecting, again when a
frame says Motive's assets changed, when an unknown id appears, and every
``modeldef_refresh_s``); ``rigid_bodies`` in the config overrides them by id. While the names
are stale (assets changed, no new definitions yet) bodies named by the definitions are held
back and counted, so an id that Motive re-used for another asset is never published under the
old name. Each rigid body becomes a pose in ENU/FLU (Motive's Y-up converted, Z-up as is), the
tracking-valid bit ``occluded`` and the mean marker error ``quality = max(0, 1 − error /
marker_error_zero_quality_m)``. Capture time: receive time minus Motive's own latency (transmit
− mid-exposure stamps over the server's clock frequency), plus the clock offset onto the app's
clock when the bridge runs elsewhere (docs/mocap.md, "Clocks").

Everything refused is counted by reason in :class:`mocap.bridges.status.StatusBook`, shown in
the status line while running and published with the bridge status.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

from mocap.base.tomlconf import ConfigError, bounds, load, positive
from mocap.bridges import natnet_wire as wire
from mocap.bridges.natnet_wire import NatNetError, NatNetFrame, parse_frame
from mocap.bridges.status import StatusBook
from mocap.streams.clock_sync import ClockConfig
from mocap.streams.ingest import yup_vec_to_enu
from mocap.streams.schema import PoseMessage, check_body_name
from mocap.streams.zenoh_io import ZenohConfig

__all__ = ["NatNetConfig", "NatNetError", "NatNetSession", "frame_to_poses", "parse_frame"]


@dataclass(frozen=True)
class NatNetConfig:
    """Where Motive is, how its stream arrives and how its rigid bodies map onto our bodies."""

    server_address: str = ""         # Motive's address; "" = passive multicast listener
    command_port: int = field(default=1510, metadata=bounds(1, 65535))
    data_port: int = field(default=1511, metadata=bounds(1, 65535))
    bind_address: str = "0.0.0.0"
    multicast_group: str = "239.255.42.99"  # "" for a unicast stream
    # the stream's NatNet version: a passive listener cannot ask Motive for it ("" refuses one)
    natnet_version: str = "4.1"
    # Passive only: take datagrams from this address alone (Motive's); "" takes any. With a
    # server address, only the server's datagrams are ever taken.
    source_address: str = ""
    up_axis: Literal["y", "z"] = "y"
    # NatNet streaming id → body name; overrides the names of the model definitions.
    rigid_bodies: tuple[tuple[int, str], ...] = ()
    only_listed: bool = False
    use_model_names: bool = True
    clock_frequency_hz: float = field(default=0.0, metadata=bounds(0.0, None))  # 0: server's
    marker_error_zero_quality_m: float = field(default=0.01, metadata=positive())
    keepalive_s: float = field(default=1.0, metadata=positive())
    connect_retry_s: float = field(default=1.0, metadata=positive())
    modeldef_retry_s: float = field(default=1.0, metadata=positive())
    modeldef_refresh_s: float = field(default=10.0, metadata=positive())
    # Nothing heard from the server this long: connect again (Motive restarted, or dropped us).
    reconnect_after_s: float = field(default=3.0, metadata=positive())
    # Motive's own latency (transmit − mid-exposure) above this is not believed.
    max_motive_latency_s: float = field(default=0.5, metadata=positive())

    def __post_init__(self) -> None:
        if not self.server_address and not self.natnet_version:
            raise ValueError("a passive listener (server_address = \"\") needs natnet_version, "
                             "e.g. \"4.1\"")
        if self.natnet_version:
            try:
                wire.parse_version(self.natnet_version)
            except NatNetError as exc:
                raise ValueError(f"natnet_version {self.natnet_version!r}: {exc}") from None
        for _, name in self.rigid_bodies:
            check_body_name(name)
        names = [n for _, n in self.rigid_bodies]
        ids = [i for i, _ in self.rigid_bodies]
        if len(set(names)) != len(names) or len(set(ids)) != len(ids):
            raise ValueError(f"rigid_bodies {list(self.rigid_bodies)!r}: each id and each name "
                             "at most once")

    @property
    def unicast(self) -> bool:
        return bool(self.server_address) and not self.multicast_group


def frame_to_poses(frame: NatNetFrame, cfg: NatNetConfig, t_receive_s: float, *,
                   names: dict[int, str] | None = None, hold: frozenset[int] = frozenset(),
                   clock_frequency_hz: float = 0.0, book: StatusBook | None = None
                   ) -> list[PoseMessage]:
    """Our pose messages (ENU/FLU, scalar-first) for the rigid bodies of one frame.

    ``names`` maps ids to body names (the model definitions merged with the config); ids
    without a name are published as ``rb<id>`` unless ``cfg.only_listed``; ids in ``hold`` are
    not published (their name is not known to be current). Bodies refused
    (never seen, non-finite) are counted in ``book``.
    """
    names = dict(cfg.rigid_bodies) if names is None else names
    listed = dict(cfg.rigid_bodies)
    t_cap = t_receive_s
    freq = cfg.clock_frequency_hz or clock_frequency_hz
    if freq > 0:
        lat = (frame.stamp_transmit - frame.stamp_mid_exposure) / freq
        if 0.0 <= lat <= cfg.max_motive_latency_s:
            t_cap -= lat
        elif book is not None:
            book.count("implausible_motive_latency")
    out = []
    for rb in frame.rigid_bodies:
        if (cfg.only_listed and rb.id not in listed) or rb.id in hold:
            continue
        body = names.get(rb.id, f"rb{rb.id}")
        qx, qy, qz, qw = rb.q_xyzw
        q = (qw, qx, qy, qz)
        n = sum(c * c for c in q) ** 0.5
        if not n > 1e-6:  # Motive sends a zero quaternion for a body never seen
            if book is not None:
                book.count("never_seen" if n == 0.0 else "bad_pose", body=body)
            continue
        q = tuple(c / n for c in q)
        if cfg.up_axis == "y":
            # yup_quat_to_enu_flu conjugates by the +90° turn about x, which turns the vector
            # part as yup_vec_to_enu turns a vector: the same result without numpy per body.
            p = yup_vec_to_enu(rb.position_m)
            q = (q[0], *yup_vec_to_enu(q[1:]))  # type: ignore[assignment]
        else:
            p = rb.position_m
        quality = max(0.0, 1.0 - rb.mean_marker_error_m / cfg.marker_error_zero_quality_m)
        try:
            out.append(PoseMessage(body=body, t_capture_s=t_cap, p_enu_m=p,  # type: ignore[arg-type]
                                   q_wxyz=q, quality=min(1.0, quality),  # type: ignore[arg-type]
                                   occluded=not rb.tracking_valid))
        except ValueError:  # NaN, or an error that makes quality NaN
            if book is not None:
                book.count("bad_pose", body=body)
    return out


class NatNetSession:
    """The client's protocol state (pure: datagrams and the time in, packets and poses out).

    :meth:`due` says which requests to send now (NAT_CONNECT until answered, keep-alives in
    unicast, model-definition requests); :meth:`feed` takes one datagram and returns the poses
    to publish. Every refused datagram or body is counted in ``book``.
    """

    def __init__(self, cfg: NatNetConfig, book: StatusBook) -> None:
        self.cfg, self.book = cfg, book
        self.commands = bool(cfg.server_address)
        self.version: wire.Version | None = (
            wire.parse_version(cfg.natnet_version) if cfg.natnet_version and not self.commands
            else None)
        self.server: wire.ServerInfo | None = None
        self.model_names: dict[int, str] | None = None
        self.ambiguous: frozenset[int] = frozenset()  # ids whose name is not theirs alone
        self.names_stale = False
        self.refused = ""           # set when the server speaks a version we cannot parse
        self._last_connect = -1e18
        self._last_keepalive = -1e18
        self._last_modeldef_req = -1e18
        self._last_modeldef = -1e18
        self._want_modeldef = self.commands and cfg.use_model_names
        self._last_frame: int | None = None
        self._last_heard = -1e18
        self.frames = 0
        book.set_state("connecting" if self.commands else "listening")

    # ----------------------------------------------------------------------- requests
    def due(self, now_s: float) -> list[bytes]:
        if not self.commands or self.refused:
            return []
        out = []
        c = self.cfg
        if self.server is not None and now_s - self._last_heard > c.reconnect_after_s:
            self.server, self._last_frame = None, None
            self._last_connect = -1e18
            # Another Motive (or the same one restarted) may have other assets under the ids.
            self.names_stale = True
            self._want_modeldef = c.use_model_names
            self.book.count("reconnects")
            self.book.set_state("connecting", f"nothing heard for {c.reconnect_after_s:g} s")
        if self.server is None:
            if now_s - self._last_connect >= c.connect_retry_s:
                self._last_connect = now_s
                out.append(wire.connect_packet())
            return out
        if c.unicast and now_s - self._last_keepalive >= c.keepalive_s:
            self._last_keepalive = now_s
            out.append(wire.request_packet(wire.NAT_KEEPALIVE))
        if c.use_model_names and now_s - self._last_modeldef >= c.modeldef_refresh_s:
            self._want_modeldef = True
        if self._want_modeldef and now_s - self._last_modeldef_req >= c.modeldef_retry_s:
            self._last_modeldef_req = now_s
            out.append(wire.request_packet(wire.NAT_REQUEST_MODELDEF))
        return out

    # ------------------------------------------------------------------------ datagrams
    def feed(self, data: bytes, t_receive_s: float) -> list[PoseMessage]:
        try:
            mid = wire.message_id(data)
        except NatNetError:
            self.book.count("malformed_frame")
            return []
        self._last_heard = t_receive_s
        if mid == wire.NAT_FRAMEOFDATA:
            return self._frame(data, t_receive_s)
        if mid == wire.NAT_SERVERINFO and self.commands:
            self._server_info(data)
        elif mid == wire.NAT_MODELDEF and self.commands:
            self._modeldefs(data, t_receive_s)
        elif mid in (wire.NAT_RESPONSE, wire.NAT_MESSAGESTRING, wire.NAT_UNRECOGNIZED_REQUEST):
            pass  # answers to commands we do not send, or Motive's log text
        else:
            self.book.count("unknown_message")
        return []

    def _server_info(self, data: bytes) -> None:
        try:
            info = wire.parse_server_info(data)
        except NatNetError:
            self.book.count("malformed_serverinfo")
            return
        try:
            self.version = wire.check_version(info.natnet_version[:2])  # type: ignore[arg-type]
        except NatNetError as exc:
            self.refused = f"{info.app_name}: {exc}"
            self.book.count("unsupported_version")
            self.book.set_state("refused", self.refused)
            return
        self.server = info
        v = ".".join(str(x) for x in info.natnet_version)
        self.book.set_state("streaming" if not self.cfg.use_model_names else "waiting_modeldef",
                            f"{info.app_name} {'.'.join(map(str, info.app_version))}, NatNet {v}")

    def _modeldefs(self, data: bytes, now_s: float) -> None:
        if self.version is None:
            self.book.count("modeldef_before_serverinfo")
            return
        try:
            defs = wire.parse_modeldefs(data, self.version)
        except NatNetError:
            self.book.count("malformed_modeldef")
            return
        names: dict[int, str] = {}
        for rb_id, name in defs.rigid_bodies:
            try:
                names[rb_id] = check_body_name(name)
            except ValueError:
                self.book.count("bad_asset_name")  # published as rb<id>
        # Two ids under one name would interleave two bodies on one key: hold both (and a
        # definition taking a name that the config gives to another id).
        listed = dict(self.cfg.rigid_bodies)
        taken = set(listed.values())
        count = Counter(names.values())
        self.ambiguous = frozenset(i for i, n in names.items() if i not in listed and (
            count[n] > 1 or n in taken))
        self.model_names = names
        self.names_stale = False
        self._want_modeldef = False
        self._last_modeldef = now_s
        if self.book.state == "waiting_modeldef":
            self.book.set_state("streaming", self.book.detail)

    def _frame(self, data: bytes, t_rx: float) -> list[PoseMessage]:
        if self.refused:
            self.book.count("unsupported_version")
            return []
        if self.version is None:
            self.book.count("frame_before_serverinfo")
            return []
        try:
            frame = parse_frame(data, self.version)
        except NatNetError:
            self.book.count("malformed_frame")
            return []
        self.frames += 1
        if self._last_frame is not None:
            gap = frame.frame_number - self._last_frame - 1
            if frame.frame_number <= self._last_frame:
                # A late datagram (never move back in time) or Motive restarted its count.
                if self._last_frame - frame.frame_number < 1000:
                    self.book.count("out_of_order_frame")
                    return []
            elif gap > 0:
                self.book.dropped(gap)
        self._last_frame = frame.frame_number
        if frame.models_changed and self.commands and self.cfg.use_model_names:
            self.names_stale = True
            self._want_modeldef = True
        names, held = self._names(frame)
        freq = self.server.clock_frequency_hz if self.server is not None else 0
        return frame_to_poses(frame, self.cfg, t_rx, names=names, hold=held,
                              clock_frequency_hz=freq, book=self.book)

    def _names(self, frame: NatNetFrame) -> tuple[dict[int, str], frozenset[int]]:
        """Names usable for this frame, and the ids that may not be named yet (held back)."""
        listed = dict(self.cfg.rigid_bodies)
        if not (self.commands and self.cfg.use_model_names):
            return listed, frozenset()
        held = set()
        for rb in frame.rigid_bodies:
            if rb.id in listed:
                continue
            if self.model_names is None or self.names_stale:
                self.book.count("held_names_stale")
                held.add(rb.id)
            elif rb.id in self.ambiguous:
                self.book.count("duplicate_name")
                held.add(rb.id)
            elif rb.id not in self.model_names:
                self.book.count("unknown_id")
                self._want_modeldef = True
                held.add(rb.id)
        return {**self.model_names, **listed} if self.model_names else listed, frozenset(held)


@dataclass(frozen=True)
class BridgeConfig:
    """``natnet.toml``: the ``[natnet]`` stream, the ``[zenoh]`` session and the ``[clock]``."""

    natnet: NatNetConfig = field(default_factory=NatNetConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    bridge_name: str = "natnet"
    status_period_s: float = field(default=1.0, metadata=positive())


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value, e.g. natnet.data_port=1511")
    ap.add_argument("--natnet-version", default=None, metavar="MAJOR.MINOR",
                    help="stream version for passive multicast (no NAT_CONNECT), e.g. 4.1")
    ap.add_argument("--frames", type=int, default=None, help="stop after this many frames")
    ap.add_argument("--idle-timeout-s", type=float, default=None,
                    help="stop after this long without a datagram")
    ap.add_argument("--quiet", action="store_true", help="no status line while running")
    ap.add_argument("--json", action="store_true", help="print the final counts as JSON")


def run_from_args(config: str | None, a: argparse.Namespace) -> int:
    overrides = list(a.set)
    if a.natnet_version:
        overrides.append(f'natnet.natnet_version="{a.natnet_version}"')
    try:
        cfg = load(BridgeConfig, config, overrides)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from mocap.bridges.natnet_io import run_bridge_process
    from mocap.bridges.status import print_status
    figures = run_bridge_process(cfg, max_frames=a.frames, idle_timeout_s=a.idle_timeout_s,
                                 on_status=None if a.quiet or a.json else print_status)
    if figures is None:
        return 130
    print(json.dumps(figures) if a.json else
          " ".join(f"{k} {v}" for k, v in figures.items() if not isinstance(v, dict)),
          flush=True)
    return 1 if figures.get("refused") else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mocap.bridges.natnet",
                                 description="Bridge OptiTrack NatNet rigid bodies to Zenoh.")
    ap.add_argument("--config", help="TOML file with [natnet] and [zenoh] tables")
    add_arguments(ap)
    a = ap.parse_args(argv)
    return run_from_args(a.config, a)


if __name__ == "__main__":
    raise SystemExit(main())
