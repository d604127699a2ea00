"""Broker credentials, ACL and config files: the generator, the script and the shipped files."""

from __future__ import annotations

import asyncio
import json
import shutil
import subprocess
import sys
from pathlib import Path

import aiomqtt
import pytest

from aaal_flight.ground.config import GroundLinkConfig, TlsConfig
from aaal_flight.ground.link import GroundLink
from aaal_flight.ground.mosquitto import (
    Accounts,
    TlsFiles,
    broker_conf_text,
    check_password,
    hash_password,
    local_broker_user,
    start_broker,
    stop_broker,
    write_broker_config,
)
from mocap.base.ports import free_tcp_port

from .conftest import PASSWORDS, REPO, SHIPPED
from .test_link_broker import running, until

SCRIPT = REPO / "scripts" / "make_broker_config.py"


def test_that_a_hash_checks_its_own_password_only() -> None:
    h = hash_password("s3cret")
    assert h.startswith("$7$101$") and check_password("s3cret", h)
    assert not check_password("s3creT", h)
    assert hash_password("s3cret") != h  # fresh salt each time


def test_that_the_shipped_password_file_holds_the_documented_test_passwords() -> None:
    lines = dict(line.split(":", 1) for line in (SHIPPED / "test.passwd").read_text().split())
    assert set(lines) == set(PASSWORDS)
    for user, password in PASSWORDS.items():
        assert check_password(password, lines[user]), user


def test_that_the_shipped_conf_and_acl_are_what_the_generator_writes() -> None:
    acc = Accounts("operator", "-", "vehicle", "-")
    from aaal_flight.ground.mosquitto import acl_text
    assert (SHIPPED / "test.acl").read_text() == acl_text(acc)
    assert (SHIPPED / "test.conf").read_text() == broker_conf_text(
        port=18830, password_file="config/mosquitto/test.passwd",
        acl_file="config/mosquitto/test.acl")
    acl = (SHIPPED / "test.acl").read_text()
    # The security rule itself: one writer of commands, and it is the operator.
    writers = [block.split("\n")[0] for block in acl.split("user ")[1:]
               if "topic write aaal/+/cmd" in block]
    assert writers == ["operator"]


def test_that_the_script_has_help_and_writes_fresh_working_credentials(tmp_path: Path) -> None:
    help_out = subprocess.run([sys.executable, str(SCRIPT), "--help"], capture_output=True,
                              text=True, check=True).stdout
    assert "--out" in help_out and "--tls-ca" in help_out
    port = free_tcp_port()
    out = tmp_path / "arena"
    res = subprocess.run([sys.executable, str(SCRIPT), "--out", str(out), "--port", str(port),
                          "--bind", "127.0.0.1", "--json"], capture_output=True, text=True,
                         check=True)
    report = json.loads(res.stdout)
    assert (out / "passwd").stat().st_mode & 0o077 == 0
    assert (out / "vehicle.password").stat().st_mode & 0o077 == 0
    again = subprocess.run([sys.executable, str(SCRIPT), "--out", str(out)],
                           capture_output=True, text=True)
    assert again.returncode == 1  # refuses to overwrite credentials without --force
    if local_broker_user():
        conf = Path(report["conf"])
        conf.write_text(conf.read_text() + f"user {local_broker_user()}\n")
    proc = start_broker(report["conf"], port=port, log_path=tmp_path / "log")
    try:
        op_pw = Path(report["operator_password_file"]).read_text().strip()
        veh_pw = Path(report["vehicle_password_file"]).read_text().strip()
        assert op_pw != PASSWORDS["operator"] and op_pw != veh_pw
        sub = subprocess.run(["mosquitto_pub", "-h", "127.0.0.1", "-p", str(port), "-u",
                              "operator", "-P", op_pw, "-t", "aaal/x/cmd", "-m", "{}"],
                             capture_output=True, text=True, timeout=10)
        assert sub.returncode == 0, sub.stderr
        bad = subprocess.run(["mosquitto_pub", "-h", "127.0.0.1", "-p", str(port), "-u",
                              "operator", "-P", PASSWORDS["operator"], "-t", "aaal/x/cmd",
                              "-m", "{}"], capture_output=True, text=True, timeout=10)
        assert bad.returncode != 0 and "not authorised" in bad.stderr
    finally:
        stop_broker(proc)


def _make_certs(d: Path) -> TlsFiles:
    def ssl(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=d, check=True, capture_output=True)
    ssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.crt",
        "-days", "2", "-subj", "/CN=aaal test CA")
    ssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "server.key", "-out", "server.csr",
        "-subj", "/CN=127.0.0.1")
    (d / "san.ext").write_text("subjectAltName=IP:127.0.0.1,IP:127.0.0.2\n")
    ssl("x509", "-req", "-in", "server.csr", "-CA", "ca.crt", "-CAkey", "ca.key",
        "-CAcreateserial", "-out", "server.crt", "-days", "2", "-extfile", "san.ext")
    return TlsFiles(str(d / "ca.crt"), str(d / "server.crt"), str(d / "server.key"),
                    free_tcp_port())


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl tool")
async def test_that_the_link_works_over_tls_when_configured(tmp_path: Path) -> None:
    tls = _make_certs(tmp_path)
    acc = Accounts("operator", "op", "vehicle", "veh")
    files = write_broker_config(tmp_path / "b", acc, port=free_tcp_port(), tls=tls,
                                run_as_user=local_broker_user())
    proc = start_broker(files.conf, port=tls.port, log_path=tmp_path / "log")
    try:
        (tmp_path / "veh.pw").write_text("veh\n")
        cfg = GroundLinkConfig(port=tls.port, vehicle_id="t", password_file=str(tmp_path /
                                                                                  "veh.pw"),
                               tls=TlsConfig(enabled=True, ca_file=tls.cafile))
        link = GroundLink(cfg)
        async with aiomqtt.Client("127.0.0.1", tls.port, username="operator", password="op",
                                  tls_params=aiomqtt.TLSParameters(ca_certs=tls.cafile)) as op:
            await op.subscribe("aaal/t/telemetry")
            async with running(link):
                await until(lambda: link.connected)
                link.publish_telemetry({"q": 0}, t_s=0.0)
                msg = await asyncio.wait_for(anext(aiter(op.messages)), 5)
        assert json.loads(msg.payload)["state"] == {"q": 0}  # type: ignore[arg-type]
        # Without TLS, the TLS port does not talk MQTT.
        plain = GroundLink(GroundLinkConfig(port=tls.port, vehicle_id="t",
                                            password_file=str(tmp_path / "veh.pw"),
                                            reconnect_min_s=0.05, reconnect_max_s=0.1,
                                            publish_timeout_s=0.5))
        async with running(plain):
            await until(lambda: plain.stats.connect_failures >= 1)
            assert not plain.connected
    finally:
        stop_broker(proc)


def test_that_no_listener_binds_all_interfaces() -> None:
    # Before, make_broker_config.py bound 0.0.0.0 by default.
    with pytest.raises(ValueError, match="not on all interfaces"):
        broker_conf_text(port=1883, password_file="/p", acl_file="/a", bind_address="0.0.0.0")
    res = subprocess.run([sys.executable, str(SCRIPT), "--help"], capture_output=True,
                         text=True, check=True)
    assert "default 127.0.0.1" in " ".join(res.stdout.split())


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl tool")
async def test_that_with_tls_the_plaintext_listener_is_on_loopback_only(tmp_path: Path) -> None:
    # The arena interface is played by 127.0.0.2 (a loopback address that is not 127.0.0.1).
    # Before, the plaintext listener was on the arena interface too: passwords in clear.
    tls = _make_certs(tmp_path)
    acc = Accounts("operator", "op", "vehicle", "veh")
    plain_port = free_tcp_port()
    files = write_broker_config(tmp_path / "b", acc, port=plain_port, bind_address="127.0.0.2",
                                tls=tls, run_as_user=local_broker_user())
    conf = files.conf.read_text()
    assert f"listener {plain_port} 127.0.0.1\n" in conf
    assert f"listener {tls.port} 127.0.0.2\n" in conf
    proc = start_broker(files.conf, host="127.0.0.2", port=tls.port, log_path=tmp_path / "log")
    try:
        with pytest.raises(aiomqtt.MqttError):
            async with aiomqtt.Client("127.0.0.2", plain_port, username="operator",
                                      password="op", timeout=2):
                pass
        async with aiomqtt.Client("127.0.0.1", plain_port, username="operator", password="op"):
            pass  # tools on the broker's own machine still reach it
        async with aiomqtt.Client("127.0.0.2", tls.port, username="operator", password="op",
                                  tls_params=aiomqtt.TLSParameters(ca_certs=tls.cafile)):
            pass
    finally:
        stop_broker(proc)


async def test_that_username_as_clientid_stops_any_login_taking_the_vehicles_id(
        tmp_path: Path) -> None:
    acc = Accounts("operator", "op", "vehicle", "veh")
    port = free_tcp_port()
    files = write_broker_config(tmp_path / "b", acc, port=port, username_as_clientid=True,
                                run_as_user=local_broker_user())
    proc = start_broker(files.conf, port=port, log_path=tmp_path / "log")
    try:
        (tmp_path / "veh.pw").write_text("veh\n")
        link = GroundLink(GroundLinkConfig(port=port, vehicle_id="t",
                                           password_file=str(tmp_path / "veh.pw"),
                                           reconnect_min_s=0.05, reconnect_max_s=0.2))
        async with running(link):
            await until(lambda: link.connected)
            for _ in range(5):  # a valid operator login that somehow knows the vehicle's id
                async with aiomqtt.Client("127.0.0.1", port, username="operator",
                                          password="op", identifier=link.client_id):
                    await asyncio.sleep(0.1)
            await asyncio.sleep(0.3)
            assert link.connected and link.stats.connects == 1
    finally:
        stop_broker(proc)

