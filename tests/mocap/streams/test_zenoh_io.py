"""Pose publisher and subscriber through real Zenoh sessions on loopback."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import pytest

from mocap.base.ports import free_tcp_port
from mocap.base.tomlconf import ConfigError, build
from mocap.streams.schema import KeyConfig
from mocap.streams.zenoh_io import (
    AuthConfig,
    PosePublisher,
    PoseSubscriber,
    ZenohConfig,
    loopback_config,
    open_session,
    zenoh_config,
)
from tests.mocap.conftest import wait_until

Q_YAW90 = (2**-0.5, 0.0, 0.0, 2**-0.5)


@pytest.fixture
def pair():
    """A listening session (subscriber side) and a connected one (publisher side)."""
    port = free_tcp_port()
    a = open_session(loopback_config(listen_port=port))
    b = open_session(loopback_config(connect_ports=[port]))
    yield a, b
    b.close()
    a.close()


def _publish_until(pub: PosePublisher, sub: PoseSubscriber, body: str, n: int = 1) -> None:
    """Publish until the subscriber has accepted ``n`` samples (routes take a moment)."""
    assert wait_until(lambda: sub.body_counters(body).accepted >= n,
                      each=lambda: pub.publish(time.monotonic(), (1, 2, 3), Q_YAW90))


def test_that_a_published_pose_arrives_with_its_fields_and_age(pair) -> None:
    a, b = pair
    sub = PoseSubscriber(a)
    pub = PosePublisher(b, "follower")
    _publish_until(pub, sub, "follower")
    t_cap = time.monotonic()
    pub.publish(t_cap, (0.5, -1.0, 2.0), Q_YAW90, (0.1, 0.0, -0.2), quality=0.9)
    assert wait_until(lambda: sub.latest("follower").msg.t_capture_s == t_cap)
    s = sub.latest("follower")
    assert s.msg.p_enu_m == (0.5, -1.0, 2.0) and s.msg.q_wxyz == Q_YAW90
    assert s.msg.v_enu_m_s == (0.1, 0.0, -0.2) and s.msg.quality == pytest.approx(0.9)
    assert s.msg.publisher_id == pub.publisher_id
    assert 0.0 <= s.msg.t_receive_s - t_cap < 1.0 and s.age_s >= s.since_receive_s >= 0.0
    assert not s.multiple_publishers
    c = sub.body_counters("follower")
    assert c.dropped == 0 and c.out_of_order == 0 and c.foreign == 0
    assert sub.bodies() == ("follower",)


def test_that_samples_reach_an_asyncio_queue_on_the_loop(pair) -> None:
    a, b = pair

    async def main() -> list:
        sub = PoseSubscriber(a)
        q = sub.queue(maxsize=1000)
        pub = PosePublisher(b, "carrier")
        got = []
        t0 = time.monotonic()
        while len(got) < 5 and time.monotonic() - t0 < 5:
            pub.publish(time.monotonic(), (0, 0, 1), (1, 0, 0, 0))
            try:
                got.append(await asyncio.wait_for(q.get(), 0.05))
            except TimeoutError:
                pass
        return got

    got = asyncio.run(main())
    assert len(got) == 5 and all(m.body == "carrier" for m in got)
    assert [m.seq for m in got] == sorted(m.seq for m in got)


def test_that_a_full_queue_keeps_the_newest_and_counts_the_drop(pair) -> None:
    a, b = pair

    async def main() -> tuple[int, int, int, int]:
        sub = PoseSubscriber(a)
        q = sub.queue(maxsize=1)
        pub = PosePublisher(b, "f")
        await asyncio.to_thread(_publish_until, pub, sub, "f", 10)
        await asyncio.sleep(0.1)  # let the loop run the hand-overs
        accepted = sub.body_counters("f").accepted
        return (q.get_nowait().seq, sub.latest("f").msg.seq, sub.counters().handover_dropped,
                accepted)

    seq, latest_seq, dropped, accepted = asyncio.run(main())
    assert seq == latest_seq and dropped == accepted - 1 >= 9


def test_that_malformed_payloads_and_body_key_mismatches_are_counted(pair) -> None:
    a, b = pair
    sub = PoseSubscriber(a)
    pub = PosePublisher(b, "f")
    _publish_until(pub, sub, "f")
    b.put("aaal/mocap/f/pose", b"garbage")
    # A valid message for body "f" put on body "g"'s key is refused too.
    from mocap.streams.schema import encode
    msg = pub.publish(time.monotonic(), (0, 0, 0), (1, 0, 0, 0))
    b.put("aaal/mocap/g/pose", encode(msg))
    assert wait_until(lambda: sub.counters().malformed == 2)
    assert sub.latest("g") is None


def test_that_a_second_publisher_on_one_key_is_flagged(pair) -> None:
    a, b = pair
    sub = PoseSubscriber(a, publisher_window_s=2.0)
    legit = PosePublisher(b, "follower")
    _publish_until(legit, sub, "follower")
    assert not sub.multiple_publishers("follower")
    spoof = PosePublisher(b, "follower")
    assert wait_until(lambda: sub.multiple_publishers("follower"),
                      each=lambda: spoof.publish(time.monotonic(), (9, 9, 9), (1, 0, 0, 0)))
    assert sub.publishers("follower") == {legit.publisher_id, spoof.publisher_id}
    assert sub.body_counters("follower").foreign >= 1
    assert sub.latest("follower").msg.publisher_id == legit.publisher_id
    assert sub.latest("follower").multiple_publishers


def test_that_only_listed_bodies_are_subscribed(pair) -> None:
    a, b = pair
    sub = PoseSubscriber(a, bodies=["carrier"])
    other = PosePublisher(b, "follower")
    pub = PosePublisher(b, "carrier")
    _publish_until(pub, sub, "carrier", 3)
    other.publish(time.monotonic(), (0, 0, 0), (1, 0, 0, 0))
    _publish_until(pub, sub, "carrier", 6)
    assert sub.bodies() == ("carrier",)


def test_that_the_key_prefix_is_configurable(pair) -> None:
    a, b = pair
    keys = KeyConfig(prefix="arena/rb")
    sub = PoseSubscriber(a, keys=keys)
    pub = PosePublisher(b, "cf1", keys=keys)
    assert pub.key == "arena/rb/cf1/pose"
    _publish_until(pub, sub, "cf1")


def test_that_user_password_auth_admits_the_right_password_and_refuses_a_wrong_one(
        tmp_path: Path) -> None:
    port = free_tcp_port()
    users = tmp_path / "users.txt"
    users.write_text("bridge:correct-horse\n")
    router = open_session(loopback_config(listen_port=port,
                                          auth=AuthConfig(dictionary_file=str(users))))
    try:
        sub = PoseSubscriber(router)
        bad = open_session(loopback_config(connect_ports=[port],
                                           auth=AuthConfig(user="bridge", password="wrong")))
        try:
            spoof = PosePublisher(bad, "follower")
            for _ in range(20):
                spoof.publish(time.monotonic(), (0, 0, 0), (1, 0, 0, 0))
                time.sleep(0.01)
            assert list(bad.info.peers_zid()) == []
        finally:
            bad.close()
        assert sub.body_counters("follower").received == 0
        good = open_session(loopback_config(connect_ports=[port],
                                            auth=AuthConfig(user="bridge",
                                                            password="correct-horse")))
        try:
            _publish_until(PosePublisher(good, "follower"), sub, "follower")
        finally:
            good.close()
    finally:
        router.close()


def test_that_the_session_config_loads_from_toml_and_refuses_bad_values() -> None:
    cfg = build(ZenohConfig, {"mode": "client", "connect": ["tcp/10.0.0.2:7447"],
                              "auth": {"user": "u", "password": "p"},
                              "keys": {"prefix": "arena/mocap"}}, source="mocap.toml")
    assert cfg.connect == ("tcp/10.0.0.2:7447",) and cfg.keys.prefix == "arena/mocap"
    j = zenoh_config(cfg).get_json("transport/auth/usrpwd")
    assert '"u"' in j and '"p"' in j
    assert zenoh_config(ZenohConfig()).get_json("scouting/multicast/enabled") == "true"
    z = zenoh_config(ZenohConfig(tx_wait_before_drop_us=7000, tx_queue_real_time=3))
    assert z.get_json("transport/link/tx/queue/congestion_control/drop/wait_before_drop") == "7000"
    assert z.get_json("transport/link/tx/queue/size/real_time") == "3"
    with pytest.raises(ConfigError, match="mocap.toml: mode"):
        build(ZenohConfig, {"mode": "satellite"}, source="mocap.toml")
    with pytest.raises(ConfigError, match="mocap.toml: auth.usr: unknown key"):
        build(ZenohConfig, {"auth": {"usr": "u"}}, source="mocap.toml")
    with pytest.raises(ConfigError, match="user and password"):
        build(ZenohConfig, {"auth": {"user": "u"}}, source="mocap.toml")
    with pytest.raises(ConfigError, match="endpoint"):
        build(ZenohConfig, {"connect": ["127.0.0.1"]}, source="mocap.toml")
