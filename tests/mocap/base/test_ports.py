"""Free loopback ports (mocap/base/ports.py): what they return can be bound at once."""

from __future__ import annotations

import socket

from mocap.base.ports import free_tcp_port, free_udp_port, free_udp_port_pair


def _bind(kind: int, port: int) -> None:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", port))
        assert s.getsockname()[1] == port


def test_that_a_free_udp_port_can_be_bound():
    _bind(socket.SOCK_DGRAM, free_udp_port())


def test_that_a_free_tcp_port_can_be_bound():
    _bind(socket.SOCK_STREAM, free_tcp_port())


def test_that_both_ports_of_a_free_udp_pair_can_be_bound():
    p = free_udp_port_pair()
    _bind(socket.SOCK_DGRAM, p)
    _bind(socket.SOCK_DGRAM, p + 1)
