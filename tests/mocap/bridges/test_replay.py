"""Recording a live pose stream and replaying it through Zenoh."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mocap.base.ports import free_tcp_port
from mocap.bridges.replay import Recorder, play, read_recording, rebase
from mocap.bridges.status import all_status_key
from mocap.bridges.status import decode as decode_status
from mocap.streams.schema import KeyConfig, MocapDecodeError, PoseMessage, to_json
from mocap.streams.zenoh_io import PosePublisher, PoseSubscriber, loopback_config, open_session
from tests.mocap.conftest import wait_until


def _m(t: float, x: float, body: str = "f") -> PoseMessage:
    return PoseMessage(body=body, t_capture_s=t, p_enu_m=(x, 0.0, 1.0), q_wxyz=(1, 0, 0, 0))


def test_that_rebase_keeps_intervals_scaled_by_speed() -> None:
    out = list(rebase([_m(10.0, 0), _m(10.5, 1), _m(11.0, 2)], t_start_s=100.0, speed=2.0))
    assert [m.t_capture_s for m in out] == [100.0, 100.25, 100.5]
    assert [m.p_enu_m[0] for m in out] == [0, 1, 2]


def test_that_play_publishes_each_sample_at_its_time_on_a_fake_clock() -> None:
    now = [50.0]
    sent: list[tuple[float, PoseMessage]] = []

    def sleep(dt: float) -> None:
        now[0] += dt

    n = play([_m(1.0, 0), _m(1.1, 1), _m(1.3, 2)],
             lambda m: sent.append((now[0], m)), clock=lambda: now[0], sleep=sleep)
    assert n == 3
    assert [round(t, 9) for t, _ in sent] == [50.0, 50.1, 50.3]
    assert all(abs(t - m.t_capture_s) < 1e-9 for t, m in sent)


def test_that_a_bad_recording_line_is_reported_with_its_number() -> None:
    lines = [to_json(_m(1.0, 0)), "", "{oops"]
    with pytest.raises(MocapDecodeError, match="line 3"):
        list(read_recording(lines))


def test_that_a_recorded_live_stream_replays_onto_zenoh(tmp_path: Path) -> None:
    port = free_tcp_port()
    a = open_session(loopback_config(listen_port=port))
    b = open_session(loopback_config(connect_ports=[port]))
    try:
        buf = io.StringIO()
        rec = Recorder(buf)
        sub = PoseSubscriber(a, on_accept=rec)
        pub = PosePublisher(b, "carrier")
        i = [0]

        def send() -> None:
            i[0] += 1
            pub.publish(time.monotonic(), (0.01 * i[0], 0.0, 1.0), (1, 0, 0, 0))

        assert wait_until(lambda: rec.count >= 20, each=send)
        # The link is ordered: once the last sample sent has arrived, none of ``pub``'s is in
        # flight to reach ``sub2`` below (a stray one did once, in CI, and looked like the replay).
        # (Samples sent before the route was up are gone; the i-th sent carries seq i - 1.)
        assert wait_until(lambda: sub.latest("carrier").msg.seq == i[0] - 1)
        sub.close()
        recorded = list(read_recording(buf.getvalue().splitlines()))
        path = tmp_path / "run.jsonl"
        path.write_text(buf.getvalue())

        # Replay with the CLI into a fresh subscriber; its status is published like a bridge's.
        sub2 = PoseSubscriber(a)
        statuses: list = []
        ss = a.declare_subscriber(all_status_key(KeyConfig()),
                                  lambda s: statuses.append(decode_status(s.payload.to_bytes())))
        proc = subprocess.run(
            [sys.executable, "-m", "mocap.bridges.replay", "play", str(path),
             "--speed", "4", "--json",
             "--set", "zenoh.multicast_scouting=false",
             "--set", f'zenoh.connect=["tcp/127.0.0.1:{port}"]'],
            capture_output=True, text=True, timeout=30)
        assert proc.returncode == 0, proc.stderr
        assert json.loads(proc.stdout)["samples"] == len(recorded)
        assert wait_until(lambda: sub2.latest("carrier") is not None)
        last = sub2.latest("carrier").msg
        assert last.publisher_id != pub.publisher_id
        assert wait_until(lambda: sub2.body_counters("carrier").accepted == len(recorded))
        c = sub2.body_counters("carrier")
        assert c.dropped == 0 and c.out_of_order == 0
        assert last.p_enu_m == recorded[-1].p_enu_m
        assert wait_until(lambda: statuses and statuses[-1].state == "done")
        (body,) = statuses[-1].bodies
        assert body.published == len(recorded) and body.publisher_id == last.publisher_id
        ss.undeclare()
    finally:
        b.close()
        a.close()
