"""Clock re-basing for bridges off the app's computer: the filter (pure), the exchange over
real Zenoh, and a NatNet bridge process whose capture times land on a shifted app clock."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from mocap.base.ports import free_tcp_port
from mocap.bridges.status import all_status_key
from mocap.bridges.status import decode as decode_status
from mocap.streams.clock_sync import ClockConfig, ClockServer, ClockSync, OffsetFilter
from mocap.streams.schema import KeyConfig
from mocap.streams.zenoh_io import PoseSubscriber, loopback_config, open_session
from tests.mocap.bridges.natnet_sim import NatNetServerSim
from tests.mocap.conftest import wait_until

SHIFT_S = 1000.0  # the "app's" clock runs this far ahead of the bridge's


def test_that_the_filter_keeps_the_fastest_exchange_of_its_window() -> None:
    f = OffsetFilter(window_s=10.0)
    f.add(0.0, 105.0, 2.0)            # round trip 2 s: offset 104 ± 1
    f.add(3.0, 103.5, 3.001)          # round trip 1 ms: offset 100.4995 ± 0.0005
    f.add(4.0, 110.0, 4.5)
    best = f.best(5.0)
    assert best.offset_s == pytest.approx(100.4995) and best.uncertainty_s == pytest.approx(5e-4)
    assert f.best(14.0).offset_s == pytest.approx(105.75)  # the fast one left the window
    assert f.best(100.0) is None
    assert f.add(5.0, 1.0, 4.0) is None and f.add(5.0, float("nan"), 6.0) is None


def test_that_clock_sync_finds_the_app_clock_over_zenoh() -> None:
    port = free_tcp_port()
    app = open_session(loopback_config(listen_port=port))
    bridge = open_session(loopback_config(connect_ports=[port]))
    server = ClockServer(app, clock=lambda: time.monotonic() + SHIFT_S)
    sync = ClockSync(bridge, ClockConfig(mode="sync", period_s=0.05, max_uncertainty_s=0.05))
    try:
        assert wait_until(lambda: sync.offset() is not None, timeout_s=10)
        est = sync.estimate()
        assert abs(est.offset_s - SHIFT_S) <= est.uncertainty_s + 1e-4
        assert server.answered >= 1 and sync.bad_replies == 0
        # A second app on another clock answers too: neither is believed.
        app2 = open_session(loopback_config(connect_ports=[port]))
        other = ClockServer(app2, clock=lambda: time.monotonic() - 5.0)
        assert wait_until(lambda: sync.conflicts >= 1 and sync.offset() is None, timeout_s=10)
        other.close()
        app2.close()
        assert wait_until(lambda: sync.offset() is not None, timeout_s=10)
        assert abs(sync.offset() - SHIFT_S) < 0.05
    finally:
        sync.close()
        server.close()
        bridge.close()
        app.close()


def test_that_a_synced_bridge_stamps_on_the_app_clock_and_an_unsynced_one_publishes_nothing(
        ) -> None:
    z_port = free_tcp_port()
    app = open_session(loopback_config(listen_port=z_port))
    app_clock = lambda: time.monotonic() + SHIFT_S  # noqa: E731
    sub = PoseSubscriber(app, clock=app_clock)
    statuses = []
    ss = app.declare_subscriber(all_status_key(KeyConfig()),
                                lambda s: statuses.append(decode_status(s.payload.to_bytes())))
    with NatNetServerSim(rate_hz=100) as sim:
        cmd = [sys.executable, "-m", "mocap.bridges.natnet", "--json", "--quiet",
               "--set", 'natnet.server_address="127.0.0.1"', "--set", 'natnet.multicast_group=""',
               "--set", f"natnet.command_port={sim.port}",
               "--set", 'natnet.bind_address="127.0.0.1"', "--set", "status_period_s=0.2",
               "--set", 'clock.mode="sync"', "--set", "clock.period_s=0.1",
               "--set", "zenoh.multicast_scouting=false",
               "--set", f'zenoh.connect=["tcp/127.0.0.1:{z_port}"]', "--idle-timeout-s", "1.0"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            # No clock server yet: frames arrive, nothing is published.
            assert wait_until(lambda: any(s.counter("clock_unsynced") > 20 for s in statuses),
                              timeout_s=15)
            assert sub.latest("follower") is None
            server = ClockServer(app, clock=app_clock)
            assert wait_until(lambda: sub.latest("follower") is not None, timeout_s=10)
            s = sub.latest("follower")
            assert 0.0 <= s.age_s < 0.5  # capture time on the app's clock, 1000 s ahead
            assert wait_until(lambda: statuses[-1].clock == "sync"
                              and abs(statuses[-1].clock_offset_s - SHIFT_S) < 0.01)
        finally:
            sim.client = None
            out, err = proc.communicate(timeout=20)
    server.close()
    ss.undeclare()
    sub.close()
    app.close()
    assert proc.returncode == 0, err
    assert json.loads(out.strip().splitlines()[-1])["counters"]["clock_unsynced"] > 20


def test_that_two_servers_on_this_machine_answer_as_one_clock() -> None:
    port = free_tcp_port()
    app = open_session(loopback_config(listen_port=port))
    ev = open_session(loopback_config(connect_ports=[port]))
    bridge = open_session(loopback_config(connect_ports=[port]))
    servers = [ClockServer(app), ClockServer(ev)]  # the app and the EV bridge, one clock
    sync = ClockSync(bridge, ClockConfig(mode="sync", period_s=0.05, max_uncertainty_s=0.05))
    try:
        assert servers[0].server_id == servers[1].server_id
        assert wait_until(lambda: sync.offset() is not None and all(s.answered for s in servers),
                          timeout_s=10)
        assert sync.conflicts == 0 and abs(sync.offset()) < 0.05
    finally:
        sync.close()
        for s in servers:
            s.close()
        for z in (bridge, ev, app):
            z.close()
