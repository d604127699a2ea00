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
