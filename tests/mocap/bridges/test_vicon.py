"""Vicon bridge behind :class:`ViconClient`: a stand-in for the Vicon system (none can exist
here, and pyvicon-datastream does not build offline), real Zenoh on loopback."""

from __future__ import annotations

import math
import threading
import time

import pytest

from mocap.base.ports import free_tcp_port
from mocap.base.tomlconf import ConfigError, build
from mocap.bridges.status import StatusBook
from mocap.bridges.vicon import ViconBridge, ViconBridgeConfig, ViconConfig, run_vicon_bridge
from mocap.streams.schema import PoseMessage
from mocap.streams.zenoh_io import PoseSubscriber, loopback_config, open_session
from tests.mocap.conftest import wait_until


class Result:
    def __init__(self, name: str) -> None:
        self.name = name


class FakeVicon:
    """Answers like the SDK: Result enums, millimetres, None for an occluded segment."""

    def __init__(self, subjects: dict[str, tuple] | None = None, period_s: float = 0.0) -> None:
        q = (math.cos(0.25), 0.0, 0.0, math.sin(0.25))  # wxyz, yaw 0.5 rad
        self.subjects = subjects if subjects is not None else {
            "Follower": ((1000.0, -2000.0, 500.0), q), "Hidden": (None, None)}
        self.frame = 10
        self.connected = False
        self.connect_calls = 0
        self.period_s = period_s
        self.latency_s = 0.004
        self.frame_ok = True

    def connect(self, host: str):
        self.connect_calls += 1
        self.connected = self.connect_calls > 1  # the first attempt fails
        return Result("Success" if self.connected else "ClientConnectionFailed")

    def is_connected(self) -> bool:
        return self.connected

    def enable_segment_data(self):
        return Result("Success")

    def get_frame(self):
        if self.period_s:
            time.sleep(self.period_s)
        self.frame += 1
        return Result("Success" if self.frame_ok else "NoFrame")

    def get_frame_number(self) -> int:
        return self.frame

    def get_latency_total(self) -> float:
        return self.latency_s

    def get_subject_count(self) -> int:
        return len(self.subjects)

    def get_subject_name(self, i: int) -> str:
        return list(self.subjects)[i]

    def get_subject_root_segment_name(self, subject: str) -> str:
        return subject

    def get_segment_global_translation(self, subject, segment):
        return self.subjects[subject][0]

    def get_segment_global_quaternion(self, subject, segment):
        return self.subjects[subject][1]


def test_that_subjects_become_poses_in_metres_and_occlusion_is_counted() -> None:
    fake, book, out = FakeVicon(), StatusBook("vicon", "vicon"), []
    t = [100.0]
    cfg = ViconConfig(subjects=(("Follower", "follower"),), reconnect_s=0.5)
    bridge = ViconBridge(fake, cfg, lambda m: out.append(m) or m, book, clock=lambda: t[0])
    bridge.step()                      # connect fails: counted, retried later
    assert book.counters()["connect_failed"] == 1 and not out
    t[0] += 1.0
    bridge.step()
    (msg,) = out
    assert isinstance(msg, PoseMessage) and msg.body == "follower"
    assert msg.p_enu_m == pytest.approx((1.0, -2.0, 0.5))
    assert msg.q_wxyz == pytest.approx((math.cos(0.25), 0, 0, math.sin(0.25)))
    assert msg.t_capture_s == pytest.approx(101.0 - 0.004)
    assert book.counters()["occluded_no_pose"] == 1
    fake.frame += 3                    # three frames lost
    bridge.step()
    assert book.counters()["dropped_frames"] == 3
    fake.frame_ok = False
    bridge.step()
    assert book.counters()["no_frame"] == 1


def test_that_the_other_quaternion_order_and_bad_poses_are_handled() -> None:
    fake = FakeVicon({"A": ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0)),   # xyzw: yaw 180°
                      "B": ((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
                      "C": ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))})
    fake.connected = True
    book, out = StatusBook("vicon", "vicon"), []
    ViconBridge(fake, ViconConfig(quaternion_order="xyzw"), lambda m: out.append(m) or m,
                book).step()
    assert [m.body for m in out] == ["A"] and out[0].q_wxyz == (0.0, 0.0, 0.0, 1.0)
    assert book.counters()["bad_pose"] == 2
    with pytest.raises(ConfigError, match="vicon.toml: quaternion_order"):
        build(ViconConfig, {"quaternion_order": "zyxw"}, source="vicon.toml")


def test_that_the_vicon_bridge_publishes_on_zenoh() -> None:
    port = free_tcp_port()
    session = open_session(loopback_config(listen_port=port))
    sub = PoseSubscriber(session)
    fake = FakeVicon(period_s=0.01)
    cfg = ViconBridgeConfig(zenoh=loopback_config(connect_ports=[port]), status_period_s=0.2,
                            vicon=ViconConfig(reconnect_s=0.05))
    result = {}
    th = threading.Thread(target=lambda: result.update(
        run_vicon_bridge(cfg, seconds=3.0, client=fake)))
    th.start()
    try:
        assert wait_until(lambda: sub.latest("Follower") is not None, timeout_s=10)
        assert sub.latest("Follower").msg.p_enu_m == pytest.approx((1.0, -2.0, 0.5))
    finally:
        th.join(timeout=15)
        sub.close()
        session.close()
    assert result["published"] >= 1 and result["counters"]["occluded_no_pose"] >= 1


def test_that_a_missing_sdk_is_said_by_name() -> None:
    try:
        import pyvicon_datastream  # noqa: F401
    except ImportError:
        from mocap.bridges.vicon import sdk_client
        with pytest.raises(ImportError, match=r"aaal\[vicon\]"):
            sdk_client()
    else:
        pytest.skip("pyvicon-datastream is installed here")


def test_that_a_subject_named_like_a_mapped_body_is_refused() -> None:
    q = (1.0, 0.0, 0.0, 0.0)
    fake = FakeVicon({"Follower": ((0.0, 0.0, 0.0), q), "follower": ((5.0, 0.0, 0.0), q)})
    fake.connected = True
    book, out = StatusBook("vicon", "vicon"), []
    ViconBridge(fake, ViconConfig(subjects=(("Follower", "follower"),)),
                lambda m: out.append(m) or m, book).step()
    assert [m.p_enu_m for m in out] == [(0.0, 0.0, 0.0)]
    assert book.counters()["duplicate_name"] == 1
    with pytest.raises(ConfigError, match="at most once"):
        build(ViconConfig, {"subjects": [["A", "x"], ["B", "x"]]}, source="vicon.toml")
