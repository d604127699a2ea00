"""The camera source places a detection with the follower attitude *at* the capture time: it
waits (bounded by ``state_wait_s``) for the attitude sample after the capture rather than hold
the one before it (the camera dry run's carrier-velocity noise, docs/flight-app.md)."""

import asyncio

import numpy as np

from aaal_flight.core.types import FollowerState
from aaal_flight.pose_sources import CameraSource, CameraSourceConfig
from aaal_flight.state_history import StateHistory


def _roll_q(roll):
    return np.array([np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0])


def _source(wait_s):
    h = StateHistory()
    for k in range(5):
        t = 0.02 * k
        h.add_position(FollowerState(t, np.zeros(3), np.zeros(3), _roll_q(0.0)))
        h.add_attitude(t, _roll_q(0.05 * k))  # rolling at 2.5 rad/s
    return CameraSource(CameraSourceConfig(state_wait_s=wait_s), h, clock=lambda: 0.0), h


async def test_that_a_detection_waits_for_the_attitude_after_its_capture_time():
    src, h = _source(0.03)
    src.clock = asyncio.get_running_loop().time
    t_img = 0.09  # 10 ms after the newest attitude (0.08)

    async def next_samples():
        await asyncio.sleep(0.008)
        h.add_position(FollowerState(0.10, np.zeros(3), np.zeros(3), _roll_q(0.0)))
        h.add_attitude(0.10, _roll_q(0.25))

    feeder = asyncio.create_task(next_samples())
    state = await src._state_at(t_img)
    await feeder
    roll = 2 * np.arctan2(state.q_wxyz[1], state.q_wxyz[0])
    assert np.isclose(roll, 0.225, atol=1e-3)  # interpolated between 0.20 and 0.25 rad
    assert src.state_held == 0


async def test_that_without_a_newer_sample_the_wait_ends_and_the_attitude_is_held():
    src, _ = _source(0.01)
    src.clock = asyncio.get_running_loop().time
    state = await src._state_at(0.09)
    roll = 2 * np.arctan2(state.q_wxyz[1], state.q_wxyz[0])
    assert np.isclose(roll, 0.20, atol=1e-3)  # the newest, held
    assert src.state_held == 1
