"""The camera source places a detection with the follower attitude *at* the capture time: it
waits (at most ``state_wait_s`` after the capture) for the attitude sample after the capture
rather than hold the one before it (docs/flight-app.md, "Camera timing")."""

import asyncio

import numpy as np

from aaal_flight.core.types import FollowerState
from aaal_flight.edges.pose_sources import CameraSource, CameraSourceConfig
from aaal_flight.edges.state_history import StateHistory


def _roll_q(roll):
    return np.array([np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0])


def _roll(state):
    return 2 * np.arctan2(state.q_wxyz[1], state.q_wxyz[0])


class _Clock:
    """A clock that moves only when told: a wait that ends proves it ended on the sample."""

    def __init__(self, t):
        self.t = t

    def __call__(self):
        return self.t


def _source(clock, wait_s=0.03):
    h = StateHistory()
    for k in range(5):
        t = 0.02 * k
        h.add_position(FollowerState(t, np.zeros(3), np.zeros(3), _roll_q(0.0)))
        h.add_attitude(t, _roll_q(0.05 * k))  # rolling at 2.5 rad/s; newest at 0.08 s
    return CameraSource(CameraSourceConfig(state_wait_s=wait_s), h, clock=clock), h


async def test_that_a_detection_waits_for_the_attitude_after_its_capture_time():
    src, h = _source(_Clock(0.09))  # the clock stands still: only the sample can end the wait

    async def next_sample():
        await asyncio.sleep(0.01)
        h.add_attitude(0.10, _roll_q(0.25))

    feeder = asyncio.create_task(next_sample())
    state = await asyncio.wait_for(src._state_at(0.09), 5.0)
    await feeder
    assert np.isclose(_roll(state), 0.225, atol=1e-3)  # interpolated between 0.20 and 0.25
    assert src.state_held == 0


async def test_that_the_wait_ends_at_its_deadline_and_the_attitude_is_then_held():
    clock = _Clock(0.09)
    src, _ = _source(clock, wait_s=0.03)

    async def time_passes():
        await asyncio.sleep(0.01)
        clock.t = 0.121  # past the capture time + state_wait_s

    mover = asyncio.create_task(time_passes())
    state = await asyncio.wait_for(src._state_at(0.09), 5.0)
    await mover
    assert np.isclose(_roll(state), 0.20, atol=1e-3)  # the newest, held
    assert src.state_held == 1


async def test_that_a_frame_already_past_its_deadline_does_not_wait():
    src, _ = _source(_Clock(0.09 + 0.05))  # detected 50 ms after its capture
    state = await asyncio.wait_for(src._state_at(0.09), 1.0)  # a wait would never end
    assert np.isclose(_roll(state), 0.20, atol=1e-3) and src.state_held == 1
