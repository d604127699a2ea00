"""The arena router's ACL for the bridge status and the app's clock, with a real router session
on loopback (the fixture of test_zenoh_acl)."""

from __future__ import annotations

import time

from mocap.bridges.status import StatusBook, StatusPublisher, all_status_key, decode
from mocap.streams.clock_sync import ClockConfig, ClockServer, ClockSync
from mocap.streams.schema import KeyConfig
from tests.mocap.conftest import wait_until
from tests.mocap.streams.test_zenoh_acl import _client, router  # noqa: F401 - the fixture


def test_that_only_the_bridge_login_publishes_status_and_only_the_app_serves_the_clock(
        router) -> None:  # noqa: F811
    port, rep = router
    pw = rep["password_files"]
    app = _client(port, "follower1", pw["follower1"])
    bridge = _client(port, "mocap-bridge", pw["mocap-bridge"])
    spoofer = _client(port, "follower1", pw["follower1"])
    got: list = []
    sub = app.declare_subscriber(all_status_key(KeyConfig()),
                                 lambda s: got.append(decode(s.payload.to_bytes())))
    server = ClockServer(app, clock=lambda: time.monotonic() + 50.0)
    sync = ClockSync(bridge, ClockConfig(mode="sync", period_s=0.05, max_uncertainty_s=0.05))
    try:
        real, fake = StatusPublisher(bridge, "natnet"), StatusPublisher(spoofer, "natnet")
        real_s = StatusBook("natnet", "natnet").snapshot(1.0)
        fake_s = StatusBook("natnet", "spoof").snapshot(1.0)

        def put() -> None:
            fake.publish(fake_s)
            real.publish(real_s)

        assert wait_until(lambda: len(got) >= 5, timeout_s=10, each=put)
        assert {s.kind for s in got} == {"natnet"}  # the vehicle login's put was dropped
        assert wait_until(lambda: sync.offset() is not None, timeout_s=10)
        assert abs(sync.offset() - 50.0) < 0.05 and server.answered >= 1
    finally:
        sync.close()
        server.close()
        sub.undeclare()
        for s in (spoofer, bridge, app):
            s.close()
