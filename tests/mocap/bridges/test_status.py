"""The bridge status: counts, rate and age (pure), its wire form, and ``aaal mocap-status``."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from mocap.base.ports import free_tcp_port
from mocap.bridges.status import (
    StatusBook,
    StatusDecodeError,
    StatusPublisher,
    decode,
    encode,
    format_lines,
    status_key,
)
from mocap.streams.schema import KeyConfig
from mocap.streams.zenoh_io import loopback_config, open_session


def _book() -> StatusBook:
    b = StatusBook("natnet", "natnet", window_s=1.0)
    for k in range(240):  # 240 Hz for one second
        t = 10.0 + k / 240
        b.published("follower", 0xABC, t - 0.004, t, occluded=k % 60 == 0)
    b.count("malformed_frame", 3)
    b.count("never_seen", body="follower")
    b.dropped(2)
    b.set_state("streaming", "Motive 3.1.0.0, NatNet 4.1.0.0")
    return b


def test_that_the_book_gives_rate_age_and_counts() -> None:
    s = _book().snapshot(11.0)
    (f,) = s.bodies
    assert f.rate_hz == pytest.approx(240, abs=1) and f.age_s == pytest.approx(0.004 + 1 / 240)
    assert (f.published, f.occluded, f.dropped, f.rejected, f.publisher_id) == (240, 4, 2, 1,
                                                                                  0xABC)
    assert s.counter("malformed_frame") == 3 and s.counter("dropped_frames") == 2
    assert _book().snapshot(13.0).bodies[0].rate_hz == 0.0  # silence: the rate falls to 0
    lines = format_lines(s)
    assert "malformed_frame 3" in lines[0] and "240.0 Hz" in lines[1] and "follower" in lines[1]


def test_that_the_wire_form_round_trips_and_refuses_others() -> None:
    s = _book().snapshot(11.0)
    assert decode(encode(s)) == s
    empty = StatusBook("x", "ros2").snapshot(1.0)
    assert decode(encode(empty)) == empty
    for bad in (b"", b"{}", b"[1]", json.dumps({**json.loads(encode(s)), "version": 9}).encode(),
                encode(s).replace(b'"rate_hz"', b'"rate"')):
        with pytest.raises(StatusDecodeError):
            decode(bad)


def test_that_aaal_mocap_status_shows_every_bridge_live(tmp_path) -> None:
    port = free_tcp_port()
    session = open_session(loopback_config(listen_port=port))
    pubs = [StatusPublisher(session, name, KeyConfig()) for name in ("natnet", "ros2")]
    bad = session.declare_publisher(status_key(KeyConfig(), "junk"))
    cfg = tmp_path / "z.toml"
    cfg.write_text(f'[zenoh]\nmulticast_scouting = false\nconnect = ["tcp/127.0.0.1:{port}"]\n'
                   '[natnet]\nignored = 1\n')
    proc = subprocess.Popen([sys.executable, "-m", "aaal_flight", "mocap-status", "--config",
                             str(cfg), "--seconds", "3", "--every-s", "0.5"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        book = _book()
        t0 = time.monotonic()
        while proc.poll() is None and time.monotonic() - t0 < 20:
            pubs[0].publish(book.snapshot(11.0))
            pubs[1].publish(StatusBook("ros2", "ros2").snapshot(1.0))
            bad.put(b"not json")
            time.sleep(0.1)
        out, err = proc.communicate(timeout=20)
    finally:
        session.close()
    assert proc.returncode == 0, err
    assert "natnet (natnet) streaming" in out and "ros2 (ros2) starting" in out
    assert "follower" in out and "240.0 Hz" in out and "undecodable" in out


def test_that_mocap_status_once_fails_when_no_bridge_is_heard() -> None:
    r = subprocess.run([sys.executable, "-m", "aaal_flight", "mocap-status", "--once",
                        "--seconds", "0.5", "--set", "zenoh.multicast_scouting=false"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 1 and "no mocap bridge" in r.stderr
