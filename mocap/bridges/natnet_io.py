"""Sockets and the loop of the NatNet bridge (the protocol itself is :class:`NatNetSession`).

One thread, ``select`` over at most two UDP sockets: the command socket (NAT_CONNECT,
keep-alives, model-definition requests and their answers; in unicast also the frames) and the
multicast data socket. Datagrams from anyone but the configured server are refused and
counted (``foreign_source``) whenever a server address is configured.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable
from typing import Any

from mocap.bridges.natnet import BridgeConfig, NatNetConfig, NatNetSession
from mocap.bridges.status import BridgeStatus, StatusBook, StatusPublisher, StatusTicker
from mocap.streams.clock_sync import ClockSync, offset_source
from mocap.streams.schema import PoseMessage
from mocap.streams.zenoh_io import PosePublisher, open_session

Clock = Callable[[], float]


def open_sockets(cfg: NatNetConfig) -> tuple[socket.socket | None, socket.socket | None]:
    """(command socket or None, multicast data socket or None) for ``cfg``."""
    cmd = data = None
    if cfg.server_address:
        cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        cmd.bind((cfg.bind_address, 0))
        cmd.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    if cfg.multicast_group or not cfg.server_address:
        data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        data.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        data.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        # A multicast socket is bound to the port on all addresses, as the SDK does: the
        # datagrams carry the group as destination, which a socket bound to one interface
        # never sees.
        data.bind(("" if cfg.multicast_group else cfg.bind_address, cfg.data_port))
    if cfg.multicast_group and data is not None:
        iface = "0.0.0.0" if cfg.bind_address in ("", "0.0.0.0") else cfg.bind_address
        mreq = socket.inet_aton(cfg.multicast_group) + socket.inet_aton(iface)
        data.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
    return cmd, data


class NatNetBridge:
    """Receives Motive's stream, publishes poses, keeps the status book (time from ``clock``)."""

    def __init__(self, cfg: NatNetConfig, publish: Callable[[PoseMessage], PoseMessage],
                 book: StatusBook, *, clock: Clock = time.monotonic,
                 clock_offset_s: Callable[[], float | None] = lambda: 0.0) -> None:
        self.cfg, self.book, self.clock = cfg, book, clock
        self.session = NatNetSession(cfg, book)
        self._publish = publish
        self._offset = clock_offset_s
        self.cmd, self.data = open_sockets(cfg)
        self.server = None
        if cfg.server_address:
            self.server = (socket.gethostbyname(cfg.server_address), cfg.command_port)
        self._source = self.server[0] if self.server else (
            socket.gethostbyname(cfg.source_address) if cfg.source_address else None)
        self.published = 0
        self.last_datagram_s = clock()

    def step(self, timeout_s: float) -> None:
        """Send what is due, then handle the datagrams that arrive within ``timeout_s``."""
        now = self.clock()
        if self.cmd is not None and self.server is not None:
            for pkt in self.session.due(now):
                try:
                    self.cmd.sendto(pkt, self.server)
                except OSError as exc:  # no route yet: retried when due again
                    self.book.set_state(self.book.state, f"send failed: {exc}")
        socks = [s for s in (self.cmd, self.data) if s is not None]
        ready, _, _ = select.select(socks, [], [], timeout_s)
        for s in ready:
            try:
                data, src = s.recvfrom(65536)
            except OSError:
                continue
            t_rx = self.clock()
            self.last_datagram_s = t_rx
            if self._source is not None and src[0] != self._source:
                self.book.count("foreign_source")
                continue
            offset = self._offset()
            for msg in self.session.feed(data, t_rx):
                if offset is None:  # a bridge off the app's computer, not synced yet
                    self.book.count("clock_unsynced", body=msg.body)
                    continue
                if offset:
                    msg = _shift(msg, offset)
                out = self._publish(msg)
                self.published += 1
                self.book.published(out.body, out.publisher_id, out.t_capture_s, t_rx + offset,
                                    occluded=out.occluded)

    def close(self) -> None:
        for s in (self.cmd, self.data):
            if s is not None:
                s.close()


def _shift(msg: PoseMessage, offset_s: float) -> PoseMessage:
    from dataclasses import replace
    return replace(msg, t_capture_s=msg.t_capture_s + offset_s)


def run_bridge_process(cfg: BridgeConfig, *, max_frames: int | None = None,
                       idle_timeout_s: float | None = None,
                       on_status: Callable[[BridgeStatus], None] | None = None,
                       clock: Clock = time.monotonic) -> dict[str, Any] | None:
    """Run the bridge with a Zenoh session until done; return the final figures."""
    session = open_session(cfg.zenoh)
    pubs: dict[str, PosePublisher] = {}
    book = StatusBook(cfg.bridge_name, "natnet")
    ticker = StatusTicker(book, StatusPublisher(session, cfg.bridge_name, cfg.zenoh.keys),
                          cfg.status_period_s, on_status)

    def publish(msg: PoseMessage) -> PoseMessage:
        if msg.body not in pubs:
            pubs[msg.body] = PosePublisher(session, msg.body, keys=cfg.zenoh.keys)
        return pubs[msg.body].publish_message(msg)

    sync = ClockSync(session, cfg.clock, cfg.zenoh.keys) if cfg.clock.mode == "sync" else None
    bridge = NatNetBridge(cfg.natnet, publish, book, clock=clock,
                          clock_offset_s=offset_source(sync, book))
    interrupted = False
    try:
        while max_frames is None or bridge.session.frames < max_frames:
            bridge.step(0.05)
            now = clock()
            ticker.tick(now)
            if bridge.session.refused:
                break
            if idle_timeout_s is not None and now - bridge.last_datagram_s > idle_timeout_s:
                break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bridge.close()
        if sync is not None:
            sync.close()
        ticker.final(clock())
        time.sleep(0.05)  # let express puts leave before the session closes
        session.close()
    if interrupted:
        return None
    counters = book.counters()
    return {"frames": bridge.session.frames,
            "malformed": sum(v for k, v in counters.items() if k.startswith("malformed")),
            "published": bridge.published,
            "occluded": sum(b.occluded for b in book.snapshot(clock()).bodies),
            "refused": bridge.session.refused, "counters": counters}
