"""The arena router from scripts/make_zenoh_router_config.py: logins and access control,
checked with a real Zenoh router session on loopback."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from aaal_flight.follower.config import load_flight_config
from mocap.base.ports import free_tcp_port
from mocap.base.tomlconf import ConfigError
from mocap.streams.zenoh_acl import RouterAccounts, router_config
from mocap.streams.zenoh_io import (
    AuthConfig,
    PosePublisher,
    PoseSubscriber,
    ZenohConfig,
    open_session,
    unauthenticated_reach,
)
from tests.mocap.conftest import wait_until

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "make_zenoh_router_config.py"


@pytest.fixture
def router(tmp_path: Path):
    """A router session on the generated config; yields (port, the script's report)."""
    port = free_tcp_port()
    out = subprocess.run([sys.executable, str(SCRIPT), "--out", str(tmp_path / "z"),
                          "--listen", f"tcp/127.0.0.1:{port}", "--vehicle", "follower1",
                          "--json"], check=True, capture_output=True, text=True, timeout=60)
    report = json.loads(out.stdout)
    r = zenoh.open(zenoh.Config.from_file(report["conf"]))
    try:
        yield port, report
    finally:
        r.close()


def _client(port: int, user: str = "", password_file: str = "", password: str = ""):
    return open_session(ZenohConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",),
                                    multicast_scouting=False,
                                    auth=AuthConfig(user=user, password=password,
                                                    password_file=password_file)))


def _spam(pub: PosePublisher, x: float, n: int = 30) -> None:
    for _ in range(n):
        pub.publish(time.monotonic(), (x, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))
        time.sleep(0.005)


def test_that_only_the_bridge_login_reaches_the_app_with_carrier_poses(router) -> None:
    port, rep = router
    pw = rep["password_files"]
    app = _client(port, "follower1", pw["follower1"])
    sub = PoseSubscriber(app, bodies=["carrier"])
    sessions = [app]
    try:
        # a vehicle's valid login publishing a carrier pose: dropped by the router's ACL
        veh = _client(port, "follower1", pw["follower1"])
        sessions.append(veh)
        spoof = PosePublisher(veh, "carrier")
        # a wrong password and no login at all: refused at the transport
        for user, password in (("mocap-bridge", "guess"), ("", "")):
            with pytest.raises(zenoh.ZError):
                sessions.append(_client(port, user, password=password))
        bridge = _client(port, "mocap-bridge", pw["mocap-bridge"])
        sessions.append(bridge)
        real = PosePublisher(bridge, "carrier")
        assert wait_until(lambda: real.matched, 5.0)
        _spam(spoof, 9.0)
        assert wait_until(lambda: sub.body_counters("carrier").accepted >= 20, 5.0,
                          step_s=0.005,
                          each=lambda: real.publish(time.monotonic(), (1.0, 0, 1), (1, 0, 0, 0)))
        _spam(spoof, 9.0)
        time.sleep(0.2)
    finally:
        sub.close()
        for s in reversed(sessions):
            s.close()
    c = sub.body_counters("carrier")
    assert c.foreign == 0 and c.publisher_conflicts == 0, "the vehicle's put reached the app"
    assert c.received == c.accepted and sub.latest("carrier").msg.p_enu_m[0] == 1.0


def test_that_the_generated_acl_denies_by_default_and_names_no_wildcard_listener() -> None:
    acc = RouterAccounts("b", "x", (("follower1", "y"),))
    cfg = router_config(acc, listen=("tcp/192.0.2.10:7447",), dictionary_file="/u")
    assert cfg["access_control"]["default_permission"] == "deny"
    assert cfg["scouting"]["multicast"]["enabled"] is False
    with pytest.raises(ValueError, match="0.0.0.0"):
        router_config(acc, listen=("tcp/0.0.0.0:7447",), dictionary_file="/u")
    with pytest.raises(ValueError, match="':'"):
        RouterAccounts("a:b", "x", ())


@pytest.mark.parametrize("zcfg, why", [
    (ZenohConfig(), "multicast"),
    (ZenohConfig(multicast_scouting=False), "every interface"),
    (ZenohConfig(mode="client", multicast_scouting=False, connect=("tcp/192.0.2.10:7447",)),
     "not on loopback"),
    (ZenohConfig(mode="client", multicast_scouting=False, connect=("tcp/127.0.0.1:7447",)),
     None),
    (ZenohConfig(mode="client", multicast_scouting=False, connect=("tcp/192.0.2.10:7447",),
                 auth=AuthConfig(user="u", password="p")), None),
])
def test_that_a_session_reaching_beyond_loopback_unauthenticated_is_named(zcfg, why) -> None:
    got = unauthenticated_reach(zcfg)
    assert (got is None) if why is None else (why in got)


def test_that_a_flight_config_refuses_an_unauthenticated_arena_router() -> None:
    # The shipped arena config authenticates: plain TCP would need a router that accepts anyone.
    cfg = load_flight_config("configs/arena_mocap.toml")
    assert cfg.mocap.zenoh.auth.user == "follower1" and cfg.mocap.zenoh.auth.password_file
    with pytest.raises(ConfigError, match="not on loopback with no authentication"):
        load_flight_config("configs/arena_mocap.toml",
                           ['mocap.zenoh.auth.user=""', 'mocap.zenoh.auth.password_file=""'])
    ok = load_flight_config("configs/arena_mocap.toml",
                            ['mocap.zenoh.auth.user=""', 'mocap.zenoh.auth.password_file=""',
                             "mocap.zenoh.allow_unauthenticated=true"])
    assert ok.mocap.zenoh.allow_unauthenticated


def test_that_a_missing_password_file_is_an_error_naming_it(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="password_file"):
        _client(free_tcp_port(), "u", str(tmp_path / "absent"))
