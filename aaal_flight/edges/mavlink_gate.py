"""A gate in front of MAVSDK: UDP on one interface, from one peer only.

MAVSDK's UDP connection takes every datagram that reaches its port, from any sender, and adds
each sender as a remote it then sends to (``UdpConnection::receive`` → ``add_remote``); the
binding (4.1) has no way to filter by source and no raw-bytes API (MAVSDK PR #3068 shows doing
the networking outside MAVSDK "if there are specific requirements"). So when
``vehicle.peer`` is set, the app does it outside: this gate binds the configured UDP address,
accepts datagrams only from the configured peer (host, and port when given; without a port the
source of the first HEARTBEAT of the configured autopilot is pinned, and nothing else is taken
from then on), and hands them to MAVSDK over one TCP connection on loopback
(``tcpout://127.0.0.1:P``), accepted once, after which the listener is closed: another process
on the machine can neither send to MAVSDK's port (there is none) nor join the TCP stream.
Everything MAVSDK sends is split into MAVLink frames and sent to the peer only.

Its own thread, not the event loop: the loop watchdog's hold and land (``hold_nowait``) are sent
from a thread while the loop is frozen, and must still get through.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading

_V2, _V1 = 0xFD, 0xFE


def split_frames(buf: bytes) -> tuple[list[bytes], bytes]:
    """Whole MAVLink v1/v2 frames at the start of ``buf``, and the incomplete rest (bytes
    before a frame start are skipped)."""
    frames: list[bytes] = []
    i, n = 0, len(buf)
    while i < n:
        start = buf[i]
        if start == _V2:
            if n - i < 3:
                break
            size = 12 + buf[i + 1] + (13 if buf[i + 2] & 1 else 0)  # + signature if signed
        elif start == _V1:
            if n - i < 2:
                break
            size = 8 + buf[i + 1]
        else:
            i += 1  # not a frame start: resynchronise
            continue
        if n - i < size:
            break
        frames.append(buf[i:i + size])
        i += size
    return frames, buf[i:]


def heartbeat_ids(datagram: bytes) -> tuple[int, int] | None:
    """(system id, component id) of a HEARTBEAT (message id 0) at the start of ``datagram``."""
    if len(datagram) >= 10 and datagram[0] == _V2 and datagram[7:10] == b"\0\0\0":
        return datagram[5], datagram[6]
    if len(datagram) >= 6 and datagram[0] == _V1 and datagram[5] == 0:
        return datagram[3], datagram[4]
    return None


def parse_peer(peer: str) -> tuple[str, int | None]:
    """``"HOST:PORT"`` or ``"HOST"`` → (host, port or None); raises ValueError."""
    host, sep, port = peer.rpartition(":")
    if not sep:
        host, port = peer, ""
    try:
        socket.inet_aton(host)
    except OSError:
        raise ValueError(f"{peer!r}: expected an IPv4 address, optionally with :PORT") from None
    if not port:
        return host, None
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{peer!r}: the port must be 1..65535")
    return host, int(port)


class PeerGate:
    """UDP ``listen`` ⇄ MAVSDK over TCP loopback, accepting only the peer's datagrams.

    ``start()`` returns the URL MAVSDK connects with; ``close()`` ends the thread."""

    def __init__(self, listen: tuple[str, int], peer: str, system_id: int,
                 component_id: int) -> None:
        self.peer_host, self.peer_port = parse_peer(peer)
        self.system_id, self.component_id = system_id, component_id
        self._listen = listen
        self.pinned: tuple[str, int] | None = (
            None if self.peer_port is None else (self.peer_host, self.peer_port))
        self.accepted = 0  # datagrams from the peer handed to MAVSDK
        self.refused = 0  # datagrams from anyone else (counted, never passed on)
        self.refused_sources: set[tuple[str, int]] = set()
        self._udp: socket.socket | None = None
        self._server: socket.socket | None = None
        self._conn: socket.socket | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> str:
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind(self._listen)
        self._udp.setblocking(False)
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.bind(("127.0.0.1", 0))
        self._server.listen(1)
        port = self._server.getsockname()[1]
        self._thread = threading.Thread(target=self._run, name="mavlink-gate", daemon=True)
        self._thread.start()
        return f"tcpout://127.0.0.1:{port}"

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for s in (self._conn, self._server, self._udp):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()

    def _allowed(self, data: bytes, addr: tuple[str, int]) -> bool:
        if self.pinned is not None:
            return addr == self.pinned
        if addr[0] != self.peer_host:
            return False
        if heartbeat_ids(data) == (self.system_id, self.component_id):
            self.pinned = addr  # first contact of the autopilot: only this source from now on
            return True
        return False

    def _run(self) -> None:
        assert self._udp is not None and self._server is not None
        sel = selectors.DefaultSelector()
        sel.register(self._udp, selectors.EVENT_READ, "udp")
        sel.register(self._server, selectors.EVENT_READ, "accept")
        pending = b""
        while not self._stop.is_set():
            for key, _ in sel.select(timeout=0.1):
                if key.data == "accept":
                    conn, addr = self._server.accept()
                    sel.unregister(self._server)
                    self._server.close()  # one connection, MAVSDK's: nobody else joins
                    conn.settimeout(0.5)  # read only when readable; a send never hangs
                    self._conn = conn
                    sel.register(conn, selectors.EVENT_READ, "tcp")
                elif key.data == "udp":
                    self._from_peer()
                else:
                    pending = self._from_mavsdk(pending, sel)

    def _from_peer(self) -> None:
        assert self._udp is not None
        while True:
            try:
                data, addr = self._udp.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # e.g. ICMP port unreachable reported on the socket: not our data
            if not self._allowed(data, addr):
                self.refused += 1
                if len(self.refused_sources) < 64:
                    self.refused_sources.add(addr)
                continue
            self.accepted += 1
            if self._conn is not None:
                with contextlib.suppress(OSError):
                    self._conn.sendall(data)

    def _from_mavsdk(self, pending: bytes, sel: selectors.BaseSelector) -> bytes:
        assert self._conn is not None and self._udp is not None
        try:
            chunk = self._conn.recv(65536)
        except OSError:
            chunk = b""
        if not chunk:  # MAVSDK went away (destroyed): nothing more to relay
            sel.unregister(self._conn)
            return b""
        frames, rest = split_frames(pending + chunk)
        if self.pinned is not None:
            for f in frames:
                with contextlib.suppress(OSError):
                    self._udp.sendto(f, self.pinned)
        return rest
