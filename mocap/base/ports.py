"""Free loopback ports for tests, dry runs and benchmarks that start their own servers.

A port is found by binding to port 0 and releasing it, so another process can take it between
the check and the use; callers that start a server on it retry or accept that rare race.
"""

from __future__ import annotations

import socket


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody uses now (bind to 0, read it, release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port nobody listens on now (bind to 0, read it, release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def free_udp_port_pair(host: str = "127.0.0.1", tries: int = 50) -> int:
    """A UDP port p with p + 1 free too (a stub world of two vehicles uses both)."""
    for _ in range(tries):
        p = free_udp_port(host)
        if p >= 65535:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind((host, p + 1))
            except OSError:
                continue
        return p
    raise RuntimeError("no free pair of UDP ports")
