"""A MAVLink relay on loopback between the stub vehicle and the app: it drops, rewrites and
observes what passes, so PX4's own reactions are timed on the wire."""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from mocap.base.px4_modes import (
    MAV_CMD_DO_SET_MODE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    AutoSubMode,
    MainMode,
    mode_name,
)


class _Side(asyncio.DatagramProtocol):
    def __init__(self, on_packet: Callable[[bytes, tuple], None]) -> None:
        self.on_packet = on_packet
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self.on_packet(data, addr)


@dataclass
class VehicleView:
    """What the relay saw of the stub vehicle (monotonic receive times)."""

    mode: str = "UNKNOWN"
    armed: bool = False
    landed_state: int = 0  # MAV_LANDED_STATE
    p_enu_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    t_last_s: float | None = None
    changes: list[tuple[float, str]] = field(default_factory=list)  # (t, "px4:HOLD"/...)
    acks: list[tuple[float, str]] = field(default_factory=list)  # COMMAND_ACKs, diagnosis


class MavlinkRelay:
    """UDP relay stub ⇄ app on loopback that can drop, rewrite and observe MAVLink.

    The stub sends to ``stub_port`` (the relay); the relay sends from its own socket to the
    app's ``app_port``, and the app answers to that socket. ``rewrite`` may return a new packet
    for an app→stub message (``None``: unchanged).
    """

    def __init__(self, stub_port: int, app_port: int, host: str = "127.0.0.1") -> None:
        self.stub_port, self.app_port, self.host = stub_port, app_port, host
        self.drop_all = False
        self.drop_setpoints = False
        self.rewrite: Callable[[Any], bytes | None] | None = None
        self.view = VehicleView()
        self.dropped = 0
        self._stub_addr: tuple | None = None
        self._stub_side: _Side | None = None
        self._app_side: _Side | None = None
        self._from_stub = mavlink.MAVLink(None)
        self._from_app = mavlink.MAVLink(None)
        for p in (self._from_stub, self._from_app):
            p.robust_parsing = True
        self._gcs = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
        self._watch = mavlink.MAVLink(None)
        self._watch.robust_parsing = True
        self._sp_times: deque[float] = deque(maxlen=300)

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        _, self._stub_side = await loop.create_datagram_endpoint(
            lambda: _Side(self._on_stub), local_addr=(self.host, self.stub_port))
        _, self._app_side = await loop.create_datagram_endpoint(
            lambda: _Side(self._on_app), local_addr=(self.host, 0))

    def close(self) -> None:
        for side in (self._stub_side, self._app_side):
            if side is not None and side.transport is not None:
                side.transport.close()

    def _on_stub(self, data: bytes, addr: tuple) -> None:
        self._stub_addr = addr
        self._observe(data)
        if self.drop_all:
            self.dropped += 1
            return
        self._app_side.transport.sendto(data, (self.host, self.app_port))

    def _on_app(self, data: bytes, addr: tuple) -> None:
        if self._stub_addr is None:
            return
        if self.drop_all:
            self.dropped += 1
            return
        self._watch_app(data)
        if self.drop_setpoints or self.rewrite is not None:
            out = bytearray()
            with contextlib.suppress(Exception):
                msgs = self._from_app.parse_buffer(data) or []
                for m in msgs:
                    if self.drop_setpoints and m.get_type() == "SET_ATTITUDE_TARGET":
                        self.dropped += 1
                        continue
                    new = self.rewrite(m) if self.rewrite is not None else None
                    out += new if new is not None else m.get_msgbuf()
                data = bytes(out)
            if not data:
                return
        self._stub_side.transport.sendto(data, self._stub_addr)

    def _watch_app(self, data: bytes) -> None:
        """For diagnosis: the setpoint stream's gaps before each mode command (PX4 refuses
        OFFBOARD after a gap > 0.5 s in the last second)."""
        now = time.monotonic()
        with contextlib.suppress(Exception):
            for m in self._watch.parse_buffer(data) or []:
                kind = m.get_type()
                if kind == "SET_ATTITUDE_TARGET":
                    self._sp_times.append(now)
                elif kind == "COMMAND_LONG" and m.command == MAV_CMD_DO_SET_MODE:
                    recent = [t for t in self._sp_times if now - t < 1.2] + [now]
                    gap = max((b - a for a, b in zip(recent, recent[1:], strict=False)),
                              default=math.inf)
                    self.view.acks.append((now, f"set_mode({int(m.param2)}): {len(recent) - 1}"
                                                f" setpoints in 1.2 s, max gap {gap:.3f} s"))

    def _observe(self, data: bytes) -> None:
        now = time.monotonic()
        try:
            msgs = self._from_stub.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a bad packet is the app's problem, not ours
            return
        v = self.view
        for m in msgs:
            kind = m.get_type()
            if kind == "HEARTBEAT":
                mode = mode_name(m.custom_mode)
                armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                if mode != v.mode:
                    v.changes.append((now, f"px4:{mode}"))
                if armed != v.armed:
                    v.changes.append((now, "px4:armed" if armed else "px4:disarmed"))
                v.mode, v.armed = mode, armed
            elif kind == "COMMAND_ACK":
                v.acks.append((now, f"ack:{m.command}={m.result}"))
            elif kind == "EXTENDED_SYS_STATE":
                v.landed_state = int(m.landed_state)
            elif kind == "LOCAL_POSITION_NED":
                v.p_enu_m = (float(m.y), float(m.x), -float(m.z))
            v.t_last_s = now

    async def spoof_to_app(self, packets: list[bytes], rate_hz: float, duration_s: float,
                           own_socket: bool = False) -> int:
        """Send ``packets`` to the app at ``rate_hz`` for ``duration_s`` (bounded), each as its
        own datagram beside the vehicle's stream, as another sender on the link would: from the
        relay's socket (the vehicle's address), or with ``own_socket`` from a socket of its
        own (another process on the machine, which cannot send from the vehicle's port)."""
        n, period = 0, 1.0 / rate_hz
        sock = None
        if own_socket:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind((self.host, 0))
        try:
            for _ in range(int(duration_s * rate_hz)):
                if self._app_side is None or self._app_side.transport is None:
                    break
                for pkt in packets:
                    if sock is not None:
                        sock.sendto(pkt, (self.host, self.app_port))
                    else:
                        self._app_side.transport.sendto(pkt, (self.host, self.app_port))
                    n += 1
                await asyncio.sleep(period)
        finally:
            if sock is not None:
                sock.close()
        return n

    def send_mode_hold(self) -> None:
        """DO_SET_MODE AUTO_LOITER to the stub, as a second GCS (or an RC switch) would."""
        msg = self._gcs.command_long_encode(
            1, 1, MAV_CMD_DO_SET_MODE, 0,
            MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_SAFETY_ARMED, MainMode.AUTO,
            AutoSubMode.LOITER, 0, 0, 0, 0)
        if self._stub_addr is not None:
            self._stub_side.transport.sendto(msg.pack(self._gcs), self._stub_addr)
