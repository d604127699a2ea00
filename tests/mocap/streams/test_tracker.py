"""Per-body bookkeeping: latest sample, losses, ordering, second publisher, ingest hook."""

from __future__ import annotations

from mocap.streams.schema import PoseMessage
from mocap.streams.tracker import PoseTracker


def _m(t: float, seq: int, pid: int = 1, body: str = "f", x: float = 0.0) -> PoseMessage:
    return PoseMessage(body=body, t_capture_s=t, p_enu_m=(x, 0.0, 1.0), q_wxyz=(1, 0, 0, 0),
                       seq=seq, publisher_id=pid)


def test_that_latest_is_the_newest_accepted_sample_with_its_age() -> None:
    tr = PoseTracker()
    assert tr.latest("f", 0.0) is None
    tr.update(_m(1.0, 0), 1.002)
    tr.update(_m(1.1, 1, x=0.5), 1.103)
    s = tr.latest("f", 1.2)
    assert s is not None and s.msg.p_enu_m[0] == 0.5
    assert abs(s.age_s - 0.1) < 1e-12 and abs(s.since_receive_s - 0.097) < 1e-12
    assert s.msg.t_receive_s == 1.103


def test_that_sequence_gaps_count_as_dropped() -> None:
    tr = PoseTracker()
    for seq in (0, 1, 4, 5, 9):
        tr.update(_m(seq * 0.01, seq), seq * 0.01)
    assert tr.counters("f").dropped == 2 + 3
    assert tr.counters("f").accepted == 5


def test_that_sequence_wrap_is_not_a_loss() -> None:
    tr = PoseTracker()
    tr.update(_m(1.0, 2**32 - 1), 1.0)
    tr.update(_m(1.1, 0), 1.1)
    assert tr.counters("f").dropped == 0


def test_that_a_late_sample_is_counted_out_of_order_and_does_not_move_the_pose_back() -> None:
    tr = PoseTracker()
    tr.update(_m(1.0, 0, x=1.0), 1.0)
    tr.update(_m(1.2, 2, x=2.0), 1.2)
    assert not tr.update(_m(1.1, 1, x=9.0), 1.21)
    assert not tr.update(_m(1.2, 2, x=9.0), 1.22)  # duplicate
    c = tr.counters("f")
    assert c.out_of_order == 2 and c.dropped == 1 and c.accepted == 2
    assert tr.latest("f", 1.3).msg.p_enu_m[0] == 2.0


def test_that_a_second_publisher_is_flagged_and_its_samples_are_not_used() -> None:
    tr = PoseTracker(publisher_window_s=0.5)
    tr.update(_m(1.0, 0, pid=1, x=1.0), 1.0)
    assert not tr.multiple_publishers("f", 1.0)
    assert not tr.update(_m(1.01, 0, pid=2, x=5.0), 1.01)
    assert tr.multiple_publishers("f", 1.02)
    assert tr.publishers("f", 1.02) == {1, 2}
    tr.update(_m(1.02, 1, pid=1, x=1.1), 1.02)
    c = tr.counters("f")
    assert c.foreign == 1 and c.publisher_conflicts == 1
    assert tr.latest("f", 1.03).msg.p_enu_m[0] == 1.1
    # The spoofer stops; after the window only the primary is live again.
    tr.update(_m(2.0, 2, pid=1), 2.0)
    assert not tr.multiple_publishers("f", 2.0)


def test_that_a_new_publisher_takes_over_when_the_primary_falls_silent() -> None:
    tr = PoseTracker(publisher_window_s=0.5)
    tr.update(_m(1.0, 0, pid=1), 1.0)
    assert tr.update(_m(2.0, 0, pid=7, x=3.0), 2.0)  # bridge restarted with a new id
    assert tr.latest("f", 2.0).msg.publisher_id == 7
    assert tr.counters("f").foreign == 0 and not tr.multiple_publishers("f", 2.0)


def test_that_ingest_rejections_are_counted_by_reason() -> None:
    def ingest(prev, msg):
        return "step" if prev is not None and abs(msg.p_enu_m[0] - prev.p_enu_m[0]) > 1 else None

    tr = PoseTracker(ingest=ingest)
    tr.update(_m(1.0, 0, x=0.0), 1.0)
    assert not tr.update(_m(1.1, 1, x=5.0), 1.1)
    assert tr.update(_m(1.2, 2, x=0.1), 1.2)
    c = tr.counters("f")
    assert c.rejected == 1 and c.rejected_by_reason == (("step", 1),)
    assert tr.latest("f", 1.2).msg.p_enu_m[0] == 0.1


def test_that_bodies_are_tracked_apart() -> None:
    tr = PoseTracker()
    tr.update(_m(1.0, 0, body="a"), 1.0)
    tr.update(_m(1.0, 0, body="b", pid=2), 1.0)
    assert tr.bodies() == ("a", "b")
    assert not tr.multiple_publishers("a", 1.0)


def test_that_one_far_future_sample_with_the_real_id_cannot_lock_out_the_real_stream() -> None:
    tr = PoseTracker(max_future_s=0.05)
    tr.update(_m(1.0, 0), 1.0)
    assert not tr.update(_m(1.0 + 1e6, 1, x=9.0), 1.01)  # the attacker's packet
    for k in range(2, 12):
        assert tr.update(_m(1.0 + 0.01 * k, k), 1.0 + 0.01 * k)
    c = tr.counters("f")
    assert c.future == 1 and c.out_of_order == 0 and c.accepted == 11
    assert tr.latest("f", 1.2).msg.p_enu_m[0] == 0.0


def test_that_a_refused_sample_does_not_move_the_ordering_mark() -> None:
    def reject_x(prev, msg):  # noqa: ANN001, ANN202 - a stand-in ingest check
        return "step" if msg.p_enu_m[0] > 1.0 else None
    tr = PoseTracker(ingest=reject_x)
    tr.update(_m(1.0, 0), 1.0)
    assert not tr.update(_m(1.04, 1, x=5.0), 1.01)  # ahead and refused
    assert tr.update(_m(1.02, 2), 1.02)             # the real one, earlier: still taken


def _spoof_copied_id(tr: PoseTracker, n: int = 40, lead_s: float = 0.04) -> None:
    """The real publisher (id 1) at 100 Hz and a copy of its id stamping ``lead_s`` ahead and
    dragging the body away at 7.9 m/s."""
    for k in range(n):
        t = 1.0 + 0.01 * k
        tr.update(_m(t, k, pid=1), t)
        tr.update(_m(t + lead_s, 10_000 + k, pid=1, x=7.9 * 0.01 * k), t + 0.001)


def test_that_a_sender_copying_the_real_id_makes_the_body_suspect() -> None:
    tr = PoseTracker()
    _spoof_copied_id(tr)
    assert tr.suspect("f", 1.4) in ("out_of_order", "seq_regression")
    assert tr.counters("f").out_of_order > 10
    assert tr.suspect("f", 3.0) is None  # the window passes


def test_that_a_second_publisher_makes_the_body_suspect() -> None:
    tr = PoseTracker()
    tr.update(_m(1.0, 0, pid=1), 1.0)
    tr.update(_m(1.01, 0, pid=2), 1.01)
    assert tr.suspect("f", 1.02) == "multiple_publishers"


def test_that_one_late_packet_alone_is_not_suspect() -> None:
    tr = PoseTracker()
    tr.update(_m(1.0, 0), 1.0)
    tr.update(_m(1.2, 2), 1.2)
    tr.update(_m(1.1, 1), 1.21)
    assert tr.suspect("f", 1.22) is None


def test_that_reacquire_is_explicit_and_counted() -> None:
    def reject_far(prev, msg):  # noqa: ANN001, ANN202
        far = prev is not None and abs(msg.p_enu_m[0] - prev.p_enu_m[0]) > 1
        return "speed_xy" if far else None
    tr = PoseTracker(ingest=reject_far)
    tr.update(_m(1.0, 0), 1.0)
    assert not tr.update(_m(3.0, 1, x=50.0), 3.0)
    assert not tr.update(_m(3.01, 2, x=50.0), 3.01)
    tr.reacquire("f")
    assert tr.update(_m(3.02, 3, x=50.0), 3.02)
    assert tr.counters("f").reacquired == 1
