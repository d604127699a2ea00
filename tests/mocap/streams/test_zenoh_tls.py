"""Mutual TLS between Zenoh sessions on loopback, with a CA and certificates made here."""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import pytest

from mocap.base.ports import free_tcp_port
from mocap.streams.zenoh_io import (
    PosePublisher,
    PoseSubscriber,
    TlsConfig,
    ZenohConfig,
    open_session,
)
from tests.mocap.conftest import wait_until

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")


def _run(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def _ca(d: Path, name: str) -> None:
    _run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key",
         "-out", f"{name}.pem", "-days", "2", "-subj", f"/CN={name}", cwd=d)


def _cert(d: Path, name: str, ca: str) -> None:
    _run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out",
         f"{name}.csr", "-subj", "/CN=localhost", cwd=d)
    (d / f"{name}.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    _run("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key",
         "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext",
         cwd=d)


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("pki")
    _ca(d, "arena-ca")
    _ca(d, "rogue-ca")
    _cert(d, "router", "arena-ca")
    _cert(d, "bridge", "arena-ca")
    _cert(d, "intruder", "rogue-ca")
    return d


def _tls(d: Path, who: str | None) -> TlsConfig:
    if who is None:
        return TlsConfig(root_ca_certificate=str(d / "arena-ca.pem"))
    return TlsConfig(root_ca_certificate=str(d / "arena-ca.pem"), certificate=str(d / f"{who}.pem"),
                     private_key=str(d / f"{who}.key"), mutual=True)


def test_that_mutual_tls_admits_a_certified_bridge_and_refuses_others(pki: Path) -> None:
    ep = f"tls/localhost:{free_tcp_port()}"
    router = open_session(ZenohConfig(listen=(ep,), multicast_scouting=False,
                                      tls=_tls(pki, "router")))
    try:
        sub = PoseSubscriber(router)
        for who in ("intruder", None):  # a cert from another CA, and no client cert at all
            s = open_session(ZenohConfig(connect=(ep,), multicast_scouting=False,
                                         tls=_tls(pki, who)))
            try:
                pub = PosePublisher(s, "follower")
                for _ in range(10):
                    pub.publish(time.monotonic(), (0, 0, 0), (1, 0, 0, 0))
                    time.sleep(0.01)
                assert list(s.info.peers_zid()) == []
            finally:
                s.close()
        assert sub.body_counters("follower").received == 0
        good = open_session(ZenohConfig(connect=(ep,), multicast_scouting=False,
                                        tls=_tls(pki, "bridge")))
        try:
            pub = PosePublisher(good, "follower")
            assert wait_until(lambda: sub.latest("follower") is not None,
                              each=lambda: pub.publish(time.monotonic(), (1, 2, 3), (1, 0, 0, 0)))
        finally:
            good.close()
    finally:
        router.close()
