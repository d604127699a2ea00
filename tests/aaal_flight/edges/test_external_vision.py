"""External vision to PX4: pure conversion, and the forwarder against the stub vehicle."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from mavsdk.asyncio.plugins.mocap import MocapAsync

from aaal_flight.edges.external_vision import (
    ExternalVisionConfig,
    ExternalVisionForwarder,
    odometry_from_pose,
)
from mocap.base.frames import quat_enu_flu_to_ned_frd, quat_from_yaw, quat_to_rotmat
from mocap.base.ports import free_tcp_port
from mocap.streams.schema import KeyConfig, PoseMessage
from mocap.streams.tracker import PoseTracker
from mocap.streams.zenoh_io import (
    PosePublisher,
    PoseSubscriber,
    checked_subscriber,
    loopback_config,
    open_session,
)
from sim_stub.world import running_stub
from tests.mocap.conftest import wait_until
from tests.sim_stub.conftest import mavsdk_system, wait_for


def _pose(t=1.0, p=(1.0, 2.0, 3.0), yaw=0.0, v=None, **kw) -> PoseMessage:
    return PoseMessage(body="follower", t_capture_s=t, p_enu_m=p,
                       q_wxyz=tuple(quat_from_yaw(yaw)), v_enu_m_s=v, **kw)


def test_that_position_and_heading_are_converted_to_ned_frd() -> None:
    # Facing north in ENU (yaw +90°) is heading 0 in NED; east 1, north 2, up 3 → N 2, E 1, D -3.
    o = odometry_from_pose(_pose(yaw=math.pi / 2), ExternalVisionConfig())
    assert np.allclose(o.p_ned_m, (2.0, 1.0, -3.0))
    assert np.allclose(o.q_ned_frd_wxyz, (1.0, 0.0, 0.0, 0.0), atol=1e-12)
    o = odometry_from_pose(_pose(yaw=0.0), ExternalVisionConfig())  # facing east: +90° in NED
    assert np.allclose(o.q_ned_frd_wxyz, (math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)))
    assert o.time_usec == 1_000_000


def test_that_velocity_goes_into_the_body_frd_child_frame_or_nan() -> None:
    # Facing east (yaw 0) and flying east at 2 m/s, climbing 1 m/s: FRD forward 2, down -1.
    o = odometry_from_pose(_pose(v=(2.0, 0.0, 1.0)), ExternalVisionConfig())
    assert np.allclose(o.v_frd_m_s, (2.0, 0.0, -1.0))
    # Facing north, flying east: that is to the right (FRD +y).
    o = odometry_from_pose(_pose(yaw=math.pi / 2, v=(2.0, 0.0, 0.0)), ExternalVisionConfig())
    assert np.allclose(o.v_frd_m_s, (0.0, 2.0, 0.0), atol=1e-12)
    assert np.isnan(odometry_from_pose(_pose(), ExternalVisionConfig()).v_frd_m_s).all()


def test_that_the_covariance_diagonal_carries_the_configured_std() -> None:
    o = odometry_from_pose(_pose(), ExternalVisionConfig(position_std_m=0.02,
                                                         attitude_std_rad=0.05))
    cov = np.zeros((6, 6))
    cov[np.triu_indices(6)] = o.pose_covariance
    assert np.allclose(np.diag(cov), [4e-4] * 3 + [2.5e-3] * 3) and not np.triu(cov, 1).any()


def test_that_only_new_fresh_visible_samples_are_forwarded() -> None:
    tr = PoseTracker()
    fwd = ExternalVisionForwarder(tr.latest, send=lambda o: None,
                                  cfg=ExternalVisionConfig(max_age_s=0.1))
    assert fwd.due(0.0) is None and fwd.counters.no_data == 1
    tr.update(_pose(t=1.0, seq=0), 1.0)
    assert fwd.due(1.01) is not None
    assert fwd.due(1.02) is None and fwd.counters.no_data == 2     # nothing new
    tr.update(_pose(t=1.03, seq=1), 1.03)
    assert fwd.due(1.2) is None and fwd.counters.stale == 1         # 170 ms old
    tr.update(_pose(t=1.21, seq=2, occluded=True), 1.21)
    assert fwd.due(1.22) is None and fwd.counters.occluded == 1


def test_that_a_sample_stamped_after_the_local_clock_is_not_forwarded() -> None:
    tr = PoseTracker(max_future_s=1.0)
    fwd = ExternalVisionForwarder(tr.latest, send=lambda o: None)
    tr.update(_pose(t=1.02, seq=0), 1.0)
    assert fwd.due(1.0) is None and fwd.counters.future == 1


def test_that_jumps_flips_and_future_stamps_never_reach_ekf2_over_zenoh() -> None:
    # The forwarder's subscriber is the app's (checked_subscriber), so a 7 m jump, a 180° yaw
    # and a +30 s stamp are refused before EKF2 could fuse them.
    port = free_tcp_port()
    session = open_session(loopback_config(listen_port=port))
    sub = checked_subscriber(session, keys=KeyConfig(), bodies=["follower"])
    pub_s = open_session(loopback_config(connect_ports=[port]))
    pub = PosePublisher(pub_s, "follower")
    sent: list[object] = []
    fwd = ExternalVisionForwarder(sub.latest, send=sent.append)
    forwarded = []
    try:
        assert wait_until(lambda: pub.matched, 5.0)
        bad = {"jump": dict(p=(8.0, 0.0, 1.0)), "flip": dict(q=tuple(quat_from_yaw(math.pi))),
               "future": dict(dt=30.0)}
        t0 = time.monotonic()  # stamps on a fixed schedule (test_own_pose says why)
        for k in range(12):
            t = t0 + 0.02 * k
            kind = (None, "jump", "flip", "future")[k % 4]
            kw = bad.get(kind, {}) if kind else {}
            pub.publish(t + kw.get("dt", 0.0), kw.get("p", (1.0, 0.0, 1.0)),
                        kw.get("q", (1.0, 0.0, 0.0, 0.0)))
            time.sleep(0.02)
            o = fwd.due(t + 0.02)
            if o is not None:
                forwarded.append(o)
        assert wait_until(lambda: sub.body_counters("follower").received >= 12, 5.0)
    finally:
        pub.close()
        pub_s.close()
        sub.close()
        session.close()
    assert forwarded, "the good samples are forwarded"
    for o in forwarded:
        assert np.allclose(o.p_ned_m, (0.0, 1.0, -1.0))                   # never the jump
        assert np.allclose(o.q_ned_frd_wxyz, quat_enu_flu_to_ned_frd(np.array([1.0, 0, 0, 0])))
        assert o.time_usec < (time.monotonic() + 1.0) * 1e6              # never +30 s
    c = sub.body_counters("follower")
    assert c.future == 3 and dict(c.rejected_by_reason) == {"step": 3, "angular_rate": 3}


def _publish_circle(port: int, stop: threading.Event) -> None:
    """The follower's mocap stream at 240 Hz, on a circle of radius 1 m at 2 m height."""
    s = open_session(loopback_config(connect_ports=[port]))
    pub = PosePublisher(s, "follower")
    t0 = time.monotonic()
    while not stop.is_set():
        t = time.monotonic()
        a = 0.5 * (t - t0)
        pub.publish(t, (math.cos(a), math.sin(a), 2.0), quat_from_yaw(a + math.pi / 2),
                    (-0.5 * math.sin(a), 0.5 * math.cos(a), 0.0))
        time.sleep(1 / 240)
    s.close()


@pytest.mark.slow
async def test_that_the_stub_vehicle_receives_odometry_in_ned_frd_at_the_set_rate() -> None:
    port = free_tcp_port()
    session = open_session(loopback_config(listen_port=port))
    sub = PoseSubscriber(session)
    stop = threading.Event()
    th = threading.Thread(target=_publish_circle, args=(port, stop), daemon=True)
    th.start()
    cfg = ExternalVisionConfig(rate_hz=40.0)
    try:
        async with running_stub(vehicles=1, gps=True) as world:
            v = world.vehicles[0]
            async with mavsdk_system(v.mavsdk_url) as system:
                await wait_for(lambda: sub.latest("follower") is not None, 5.0, "mocap")
                fwd = ExternalVisionForwarder(sub.latest, MocapAsync(system).set_odometry, cfg)
                t_start = time.monotonic()
                counters = await fwd.run(duration_s=1.5)
                await wait_for(lambda: len([r for r in v.recorder.vision
                                            if r.t_mono_s >= t_start]) >= counters.sent,
                               2.0, "odometry at the stub")
    finally:
        stop.set()
        th.join(5)
        sub.close()
        session.close()
    odo = [r for r in v.recorder.vision if r.kind == "ODOMETRY" and r.t_mono_s >= t_start]
    assert counters.errors == 0, counters.last_error
    assert len(odo) == counters.sent
    # 40 Hz for 1.5 s: 60 ticks, never more (an absolute schedule cannot burst); how many a
    # busy shared machine lets through is timing, not a property: only a sanity floor here
    assert 15 <= counters.sent <= 61
    for r in odo:
        f = r.fields
        assert f["frame_id"] == 14 and f["child_frame_id"] == 12  # MOCAP_NED, BODY_FRD
        n, e, d = f["x"], f["y"], f["z"]
        assert d == pytest.approx(-2.0, abs=1e-5) and math.hypot(n, e) == pytest.approx(1, 1e-5)
        # Heading: the body faces along the circle's tangent; in NED yaw = atan2(E, N) of it.
        a = math.atan2(n, e)  # the ENU angle of the position on the circle
        q = np.array(f["q"])
        fwd_ned = quat_to_rotmat(q) @ np.array([1.0, 0.0, 0.0])
        tangent_ned = np.array([math.cos(a), -math.sin(a), 0.0])   # ENU (-sin, cos) in NED
        assert np.allclose(fwd_ned, tangent_ned, atol=1e-4)
        # Velocity in the child frame: 0.5 m/s straight ahead.
        assert np.allclose([f["vx"], f["vy"], f["vz"]], [0.5, 0.0, 0.0], atol=1e-4)
