"""The stub world's Zenoh streams: true poses in the mocap format, rendered camera frames."""

from __future__ import annotations

import asyncio
import threading
import time

import numpy as np
import pytest

from mocap.base.ports import free_tcp_port
from mocap.streams.image import decode_image, image_key
from mocap.streams.schema import decode
from mocap.streams.zenoh_io import loopback_config, open_session
from sim_stub.world import running_stub
from sim_stub.world_streams import (
    CameraStreamConfig,
    PoseSampler,
    PoseStreamConfig,
    TruePose,
    ZenohStreams,
)
from tests.sim_stub.conftest import wait_for


def _pose(t: float) -> TruePose:
    return TruePose("follower", t, np.array([t, 0.0, 1.0]), np.array([1.0, 0, 0, 0]),
                    np.zeros(3))


def test_that_the_sampler_keeps_rate_latency_and_dropouts():
    s = PoseSampler(PoseStreamConfig(rate_hz=50.0, latency_s=0.03, dropout_prob=0.2, seed=1))
    released = []
    for k in range(1000):  # 5 s at 200 Hz ticks
        t = k * 0.005
        s.capture(t, [_pose(t)])
        released += [(t, r) for r in s.release(t)]
    assert s.captured + s.dropped == pytest.approx(250, abs=2)  # 50 Hz for 5 s
    assert 0.1 < s.dropped / (s.captured + s.dropped) < 0.3
    lat = np.array([t - r.t_mono_s for t, r in released])
    assert lat.min() >= 0.03 - 1e-9 and lat.max() < 0.03 + 0.005 + 1e-9
    # the sample is the pose of its capture time
    assert all(r.p_enu_m[0] == pytest.approx(r.t_mono_s) for _, r in released)


def test_that_position_noise_has_the_configured_spread():
    s = PoseSampler(PoseStreamConfig(rate_hz=1000.0, latency_s=0.0, position_noise_m=0.01))
    out = []
    for k in range(2000):
        t = k * 0.001
        s.capture(t, [_pose(0.0)])
        out += s.release(t)
    err = np.array([r.p_enu_m - np.array([0.0, 0.0, 1.0]) for r in out])
    assert err.std(axis=0) == pytest.approx([0.01] * 3, rel=0.15)


async def test_that_true_poses_and_frames_arrive_on_zenoh():
    port = free_tcp_port()
    pub_session = open_session(loopback_config(listen_port=port))
    sub_session = open_session(loopback_config(connect_ports=[port]))
    got: dict[str, list] = {"follower": [], "carrier": [], "pad": []}
    frames: list = []
    lock = threading.Lock()

    def on_pose(sample):
        msg = decode(bytes(sample.payload.to_bytes()))
        with lock:
            got[msg.body].append(msg)

    def on_frame(sample):
        with lock:
            frames.append(decode_image(bytes(sample.payload.to_bytes())))

    subs = [sub_session.declare_subscriber("aaal/mocap/*/pose", on_pose),
            sub_session.declare_subscriber(image_key("follower"), on_frame)]
    try:
        async with running_stub(vehicles=2, gps=True) as world:
            world.streams = ZenohStreams(
                pub_session, ["follower", "carrier", "pad"],
                PoseStreamConfig(rate_hz=50.0, latency_s=0.0),
                CameraStreamConfig(rate_hz=5.0))
            await wait_for(lambda: len(got["pad"]) >= 20 and len(frames) >= 3, 10.0,
                           "poses and frames")
            f = world.vehicle("follower").sim.state
            c = world.vehicle("carrier")
            with lock:
                last_f, last_c, last_pad = got["follower"][-1], got["carrier"][-1], got["pad"][-1]
            np.testing.assert_allclose(last_f.p_enu_m, f.p_enu_m, atol=1e-6)  # at rest
            np.testing.assert_allclose(last_c.p_enu_m, c.sim.state.p_enu_m, atol=1e-6)
            assert last_pad.p_enu_m[2] == pytest.approx(c.cfg.pad_height_m)
            assert frames[-1].image.ndim == 2 and frames[-1].image.size > 0
            world.streams.close()
            world.streams = None
            await asyncio.sleep(0)
    finally:
        for s in subs:
            s.undeclare()
        sub_session.close()
        pub_session.close()


async def test_that_frames_are_published_their_latency_after_capture_and_keep_its_time():
    port = free_tcp_port()
    pub_session = open_session(loopback_config(listen_port=port))
    sub_session = open_session(loopback_config(connect_ports=[port]))
    arrivals: list[tuple[float, float]] = []  # (capture time carried, receive time)
    lock = threading.Lock()

    def on_frame(sample):
        msg = decode_image(bytes(sample.payload.to_bytes()))
        with lock:
            arrivals.append((msg.t_capture_s, time.monotonic()))

    sub = sub_session.declare_subscriber(image_key("follower"), on_frame)
    try:
        async with running_stub(vehicles=2, gps=True) as world:
            world.streams = ZenohStreams(pub_session, ["follower", "pad"],
                                         PoseStreamConfig(rate_hz=0.0),
                                         CameraStreamConfig(rate_hz=10.0, latency_s=0.1))
            await wait_for(lambda: len(arrivals) >= 12, 10.0, "frames")
            world.streams.close()
            world.streams = None
            await asyncio.sleep(0)
    finally:
        sub.undeclare()
        sub_session.close()
        pub_session.close()
    with lock:
        ages = [r - c for c, r in arrivals]
        captures = [c for c, _ in arrivals]
    # never earlier than the latency (a lower bound: a busy machine only adds to it) …
    assert min(ages) >= 0.1 - 1e-3
    # … and each frame still carries its own capture time: a new one per frame, 0.1 s apart
    # at 10 Hz. A frame is captured at the first stub tick at or after its slot, so one late
    # tick moves one capture time (two spacings, one up and one down: 0.115 then 0.09 on a
    # loaded CI machine); the median spacing over 11 is the rate, whatever the load did
    spacings = np.diff(captures)
    assert np.all(spacings > 0)
    assert np.median(spacings) == pytest.approx(0.1, abs=0.011)
