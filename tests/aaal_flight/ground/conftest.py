"""A real mosquitto on a free loopback port, with the shipped test password file and ACL."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from aaal_flight.ground.config import GroundLinkConfig
from aaal_flight.ground.mosquitto import (
    broker_conf_text,
    find_mosquitto,
    local_broker_user,
    start_broker,
    stop_broker,
)
from mocap.base.ports import free_tcp_port

REPO = Path(__file__).resolve().parents[3]
SHIPPED = REPO / "config" / "mosquitto"
PASSWORDS = {"operator": "aaal-test-operator", "vehicle": "aaal-test-vehicle",
             "intruder": "aaal-test-intruder"}


@dataclass
class Broker:
    dir: Path
    port: int
    host: str = "127.0.0.1"
    proc: subprocess.Popen[bytes] | None = field(default=None)

    @property
    def conf(self) -> Path:
        return self.dir / "mosquitto.conf"

    @property
    def log(self) -> Path:
        return self.dir / "broker.log"

    def start(self) -> None:
        self.proc = start_broker(self.conf, host=self.host, port=self.port, log_path=self.log)

    def stop(self, *, kill: bool = False) -> None:
        if self.proc is not None:
            stop_broker(self.proc, kill=kill)
            self.proc = None

    def link_config(self, user: str = "vehicle", **kw: object) -> GroundLinkConfig:
        pw = self.dir / f"{user}.password"
        pw.write_text(PASSWORDS.get(user, "wrong-password") + "\n")
        base: dict[str, object] = dict(host=self.host, port=self.port, vehicle_id="test1",
                                       username=user, password_file=str(pw),
                                       reconnect_min_s=0.05, reconnect_max_s=0.5,
                                       publish_timeout_s=1.0)
        base.update(kw)
        return GroundLinkConfig(**base)  # type: ignore[arg-type]


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    if find_mosquitto() is None:
        pytest.fail("mosquitto is not installed (apt-get install -y mosquitto)")
    shutil.copy(SHIPPED / "test.passwd", tmp_path / "passwd")
    shutil.copy(SHIPPED / "test.acl", tmp_path / "acl")
    b = Broker(tmp_path, free_tcp_port())
    b.conf.write_text(broker_conf_text(port=b.port, password_file=str(tmp_path / "passwd"),
                                       acl_file=str(tmp_path / "acl"),
                                       run_as_user=local_broker_user()))
    b.start()
    try:
        yield b
    finally:
        b.stop()
