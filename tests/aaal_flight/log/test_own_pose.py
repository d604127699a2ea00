"""The follower's own mocap pose in the flight log: through the carrier's ingest checks (real
Zenoh on loopback), refused samples counted and never logged."""

import asyncio
import math
import time

import numpy as np

from aaal_flight.log.own_pose import OwnPoseLog
from aaal_flight.log.reader import iter_messages
from aaal_flight.log.schemas import stamp_s
from aaal_flight.log.writer import FOLLOWER_MOCAP_TOPIC, FlightLog
from mocap.base.frames import quat_from_yaw
from mocap.base.ports import free_tcp_port
from mocap.streams.schema import KeyConfig
from mocap.streams.zenoh_io import (
    PosePublisher,
    checked_subscriber,
    loopback_config,
    open_session,
)
from tests.mocap.conftest import wait_until


async def test_that_only_checked_follower_samples_are_logged_and_the_refused_counted(tmp_path):
    port = free_tcp_port()
    session = open_session(loopback_config(listen_port=port))
    sub = checked_subscriber(session, keys=KeyConfig(), bodies=["follower"])
    pub_s = open_session(loopback_config(connect_ports=[port]))
    pub = PosePublisher(pub_s, "follower")
    log = FlightLog(tmp_path / "f")
    own = OwnPoseLog(sub, "follower", log)
    sent = []
    try:
        assert wait_until(lambda: pub.matched, 5.0)
        # capture stamps on a fixed 50 Hz schedule, never ahead of the clock (each turn
        # sleeps 0.02 s or more): the flip is then always judged 0.04 s after the last good
        # sample (a turn rate 78 rad/s), not after however long a loaded machine stalled
        t0 = time.monotonic()
        for k in range(20):
            t = t0 + 0.02 * k
            kind = (None, "jump", "flip", "future")[k % 4]
            p = (8.0, 0.0, 1.0) if kind == "jump" else (1.0 + 0.001 * k, 0.0, 1.0)
            q = tuple(quat_from_yaw(math.pi)) if kind == "flip" else (1.0, 0.0, 0.0, 0.0)
            pub.publish(t + (30.0 if kind == "future" else 0.0), p, q)
            if kind is None:
                sent.append((t, p))
            await asyncio.sleep(0.02)
            own.drain()
        pub_s.put("aaal/mocap/follower/pose", b"garbage")  # hostile bytes: counted, not logged
        assert wait_until(lambda: sub.counters().malformed == 1, 5.0)
        await asyncio.sleep(0.1)
        own.drain()
    finally:
        pub.close()
        pub_s.close()
    c = own.counters()
    log.close()
    sub.close()
    session.close()
    assert c["logged"] == len(sent) == 5 and c["errors"] == 0, c
    assert c["rejected"] == 10 and c["future"] == 5 and c["malformed"] == 1, c
    poses = [m.json() for m in iter_messages(tmp_path / "f", [FOLLOWER_MOCAP_TOPIC])]
    raw = [m.json() for m in iter_messages(tmp_path / "f", ["/mocap/follower"])]
    tf = [m.json() for m in iter_messages(tmp_path / "f", ["/tf"])]
    assert len(poses) == len(raw) == len(tf) == len(sent)
    # only the good samples, at their capture times: never the jump, the flip or +30 s
    for d, r, (t, p) in zip(poses, raw, sent, strict=True):
        assert abs(stamp_s(d["timestamp"]) - t) < 1e-6
        pos = d["pose"]["position"]
        assert np.allclose([pos["x"], pos["y"], pos["z"]], p)
        assert r["t_capture_s"] == t and r["t_receive_s"] >= t
    assert {x["child_frame_id"] for x in tf} == {"follower_mocap"}


async def test_that_the_followers_samples_never_reach_the_carrier_measurements(tmp_path):
    # the mocap source's own session gives the log a subscriber of its own for the follower:
    # its samples (good or hostile) are not carrier measurements and do not move the carrier
    # stream's counters, which the supervisor watches
    from aaal_flight.edges.pose_sources import MocapSource, MocapSourceConfig
    from aaal_flight.edges.state_history import StateHistory
    port = free_tcp_port()
    pub_s = open_session(loopback_config(listen_port=port))
    carrier, follower = PosePublisher(pub_s, "carrier"), PosePublisher(pub_s, "follower")
    src = MocapSource(MocapSourceConfig(zenoh=loopback_config(connect_ports=[port]),
                                        pad_offset_body_m=(0.0, 0.0, 0.0), wait_publisher_s=5.0),
                      StateHistory(span_s=2.0))
    log = FlightLog(tmp_path / "f")

    async def keep_publishing_carrier():
        while True:
            carrier.publish(time.monotonic(), (5.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))
            await asyncio.sleep(0.01)
    feeder = asyncio.create_task(keep_publishing_carrier())
    try:
        await src.start()
        own = OwnPoseLog(src.subscribe_body("follower"), "follower", log)
        meas = []
        for k in range(20):
            bad = k % 2 == 1  # every other one a 7 m jump
            follower.publish(time.monotonic(), (8.0 if bad else 1.0, 0.0, 1.0),
                             (1.0, 0.0, 0.0, 0.0))
            pub_s.put("aaal/mocap/follower/pose", b"garbage")
            await asyncio.sleep(0.02)
            meas += src.drain()
            own.drain()
        # every garbage payload counted before the counts are read (Zenoh's thread may still
        # be delivering the last ones on a loaded machine)
        for _ in range(500):
            if own.counters()["malformed"] >= 20:
                break
            await asyncio.sleep(0.01)
        meas += src.drain()
        own.drain()
        status = src.status()
    finally:
        feeder.cancel()
        await src.stop()
        carrier.close()
        follower.close()
        pub_s.close()
    c = own.counters()
    log.close()
    assert meas and all(np.allclose(m.p_enu_m, (5.0, 0.0, 1.0)) for m in meas)
    assert c["logged"] >= 8 and c["rejected"] >= 8 and c["malformed"] >= 15, c
    assert status.mocap_rejected == 0 and status.mocap_malformed == 0, status
    assert {m.json()["body"] for m in iter_messages(tmp_path / "f", ["/mocap/follower"])} == \
        {"follower"}


def test_that_a_follower_pose_log_that_cannot_start_is_told_and_the_flight_goes_on():
    from types import SimpleNamespace

    from aaal_flight.edges.pose_sources import MocapSource, MocapSourceConfig
    from aaal_flight.edges.state_history import StateHistory
    from aaal_flight.follower.bringup import Bringup
    from aaal_flight.follower.config import FlightConfig
    events = []
    app = SimpleNamespace(cfg=FlightConfig(), link=None, log=object(), _tasks=[],
                          source=MocapSource(MocapSourceConfig(), StateHistory(span_s=1.0)),
                          _event=lambda kind, **f: events.append((kind, f["text"])))
    # the source's session is not open: subscribe_body raises; the bring-up says so, no task
    assert Bringup(app).start_own_pose_log() is None
    assert app._tasks == [] and events and events[0][0] == "own_pose_log"
    assert "not logged" in events[0][1]
