"""GroundLink's control-loop side without a broker: bounded queues, throttling, busy refusal."""

from __future__ import annotations

import inspect
import json

import numpy as np

from aaal_flight.ground.config import GroundLinkConfig
from aaal_flight.ground.link import GroundLink
from aaal_flight.ground.schema import command_payload, encode


def test_that_publish_methods_are_plain_functions_not_coroutines() -> None:
    for name in ("publish_telemetry", "publish_event", "take_commands"):
        assert not inspect.iscoroutinefunction(getattr(GroundLink, name)), name


def test_that_telemetry_is_throttled_to_its_rate_and_drops_the_oldest() -> None:
    link = GroundLink(GroundLinkConfig(telemetry_rate_hz=10.0, telemetry_queue_len=3))
    sent = [link.publish_telemetry({"i": i}, t_s=0.01 * i) for i in range(100)]  # 1 s at 100 Hz
    assert sum(sent) == 10
    queued = [json.loads(p)["state"]["i"] for p in link._telemetry]
    assert queued == [70, 80, 90]  # the newest three
    assert link.stats.telemetry_dropped == 7


def test_that_the_sample_is_frozen_when_published() -> None:
    link = GroundLink(GroundLinkConfig())
    e_p = np.array([1.0, 2.0, np.nan])
    link.publish_telemetry({"e_p_m": e_p, "armed": np.bool_(True)}, t_s=0.0)
    e_p[0] = 99.0
    state = json.loads(link._telemetry[0])["state"]
    assert state == {"e_p_m": [1.0, 2.0, None], "armed": True}


def test_that_events_drop_the_oldest_and_count_it() -> None:
    link = GroundLink(GroundLinkConfig(event_queue_len=2))
    for i in range(5):
        link.publish_event("tick", str(i), t_s=float(i))
    assert [json.loads(p)["text"] for _, p in link._outbox] == ["3", "4"]
    assert link.stats.events_dropped == 3


def test_that_a_full_command_queue_refuses_with_busy_and_an_event() -> None:
    link = GroundLink(GroundLinkConfig(command_queue_len=1), clock=lambda: 5.0)
    first, second = (link.handle_command_payload(encode(command_payload(
        seq, kind, session="cd" * 8, to=link.session))) for seq, kind in ((1, "hold"), (2, "land")))
    assert first.accepted and not second.accepted and second.reason.code == "busy"
    outbox = [(topic.rsplit("/", 1)[-1], json.loads(p)) for topic, p in link._outbox]
    assert [(leaf, d.get("status") or d.get("kind")) for leaf, d in outbox] == [
        ("ack", "accepted"), ("event", "command_refused"), ("ack", "refused")]
    assert [c.seq for c in link.take_commands()] == [1] and link.take_commands() == []


def test_that_unencodable_data_is_counted_not_raised_into_the_control_loop() -> None:
    link = GroundLink(GroundLinkConfig())
    assert link.publish_telemetry({"bad": object()}, t_s=0.0) is False
    link.publish_event("x", "y", {"bad": {1, 2}}, t_s=0.0)
    assert link.stats.encode_errors == 2 and not link._telemetry and not link._outbox
    assert link.publish_telemetry({"ok": 1}, t_s=0.0)
    assert json.loads(link._telemetry[0])["n"] == 1  # no gap from the failed sample
