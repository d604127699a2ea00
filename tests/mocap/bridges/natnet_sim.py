"""A NatNet server simulator on 127.0.0.1 (what Motive does on its command port, in unicast).

Answers NAT_CONNECT with NAT_SERVERINFO, NAT_REQUEST_MODELDEF with NAT_MODELDEF, counts
NAT_KEEPALIVE, and streams frames of data at ``rate_hz`` to the address that connected. Like
Motive, it stops streaming to a unicast client that sent no keep-alive for ``client_timeout_s``.
Changing the assets (:meth:`set_bodies`) sets the "tracked models changed" bit on the next
frame, as Motive does.
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time

from tests.mocap.bridges import natnet_build as nb


class NatNetServerSim:
    def __init__(self, *, version: tuple[int, int, int, int] = (4, 1, 0, 0),
                 bodies: dict[int, str] | None = None, rate_hz: float = 100.0,
                 client_timeout_s: float = 3.0, clock_hz: int = 10_000_000) -> None:
        self.version = version
        self.bodies = dict(bodies if bodies is not None else {1: "follower", 2: "carrier"})
        self.rate_hz, self.client_timeout_s, self.clock_hz = rate_hz, client_timeout_s, clock_hz
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.002)
        self.port = self.sock.getsockname()[1]
        self.client: tuple[str, int] | None = None
        self.last_heard = 0.0
        self.connects = self.keepalives = self.modeldef_requests = 0
        self.requested_version: tuple[int, ...] = ()
        self.frames_sent = 0
        self.frame_number = 100
        self.send_times: dict[int, float] | None = None  # frame number → send time, if asked
        self.motive_latency_ticks = clock_hz // 250       # mid-exposure 4 ms before transmit
        self._models_changed = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> NatNetServerSim:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()

    def set_bodies(self, bodies: dict[int, str]) -> None:
        with self._lock:
            self.bodies = dict(bodies)
            self._models_changed = True

    def inject(self, datagram: bytes) -> None:
        """Send raw bytes to the connected client (hostile input)."""
        if self.client is not None:
            self.sock.sendto(datagram, self.client)

    def pose_of(self, rb_id: int, k: int) -> tuple[tuple[float, float, float],
                                                    tuple[float, float, float, float]]:
        """Body ``rb_id``'s Y-up pose in frame ``k``: x = id, y (up) = 1, z moving slowly."""
        a = 0.01 * k
        return (float(rb_id), 1.0, 0.1 * math.sin(a)), (0.0, math.sin(a / 2), 0.0, math.cos(a / 2))

    def _frame(self) -> bytes:
        with self._lock:
            bodies = sorted(self.bodies)
            params = 0x02 if self._models_changed else 0
            self._models_changed = False
        self.frame_number += 1
        k = self.frame_number
        if self.send_times is not None:  # the bench: Motive's "up" axis carries the frame number
            poses = {i: ((float(i), float(k), 0.0), (0.0, 0.0, 0.0, 1.0)) for i in bodies}
        else:
            poses = {i: self.pose_of(i, k) for i in bodies}
        rbs = [(i, *poses[i], 0.0005, True) for i in bodies]
        t = int(time.monotonic() * self.clock_hz)
        return nb.frame(self.version[:2], rbs, frame_number=self.frame_number,  # type: ignore[arg-type]
                        mid_exposure=t - self.motive_latency_ticks, transmit=t, params=params)

    def _answer(self, data: bytes, src: tuple[str, int]) -> None:
        if len(data) < 4:
            return
        mid = struct.unpack_from("<H", data)[0]
        if mid == 0:  # NAT_CONNECT
            self.connects += 1
            self.requested_version = tuple(data[4 + 265:4 + 269])
            self.client, self.last_heard = src, time.monotonic()
            self.sock.sendto(nb.server_info(self.version, clock_hz=self.clock_hz), src)
        elif mid == 4:  # NAT_REQUEST_MODELDEF
            self.modeldef_requests += 1
            with self._lock:
                bodies = sorted(self.bodies.items())
            self.sock.sendto(nb.modeldef(self.version[:2], bodies), src)  # type: ignore[arg-type]
        elif mid == 10:  # NAT_KEEPALIVE
            self.keepalives += 1
            if src == self.client:
                self.last_heard = time.monotonic()

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        t_next = time.monotonic()
        while not self._stop.is_set():
            try:
                data, src = self.sock.recvfrom(65536)
                self._answer(data, src)
            except (TimeoutError, BlockingIOError):
                pass
            except OSError:
                return
            now = time.monotonic()
            if self.client is not None and now - self.last_heard > self.client_timeout_s:
                self.client = None  # Motive forgets a silent unicast client
            if now >= t_next:
                t_next = max(t_next + period, now - period)
                if self.client is not None:
                    frame = self._frame()
                    if self.send_times is not None:
                        self.send_times[self.frame_number] = time.monotonic()
                    self.sock.sendto(frame, self.client)
                    self.frames_sent += 1
