"""The ground-link row's broker: a real mosquitto with the shipped test users."""

from __future__ import annotations

import shutil
from pathlib import Path

from aaal_flight.resources import shipped_dir
from mocap.base.ports import free_tcp_port

SHIPPED_USERS = shipped_dir("mosquitto")


class FaultBroker:
    """A real mosquitto with the shipped test users (config/mosquitto)."""

    def __init__(self, directory: Path) -> None:
        from aaal_flight.ground.mosquitto import broker_conf_text, local_broker_user
        self.dir = directory
        self.dir.mkdir(parents=True, exist_ok=True)
        shutil.copy(SHIPPED_USERS / "test.passwd", self.dir / "passwd")
        shutil.copy(SHIPPED_USERS / "test.acl", self.dir / "acl")
        (self.dir / "vehicle.password").write_text("aaal-test-vehicle\n")
        self.port = free_tcp_port()
        self.conf = self.dir / "mosquitto.conf"
        self.conf.write_text(broker_conf_text(
            port=self.port, password_file=str(self.dir / "passwd"),
            acl_file=str(self.dir / "acl"), run_as_user=local_broker_user()))
        self.proc = None

    def start(self) -> None:
        from aaal_flight.ground.mosquitto import start_broker
        self.proc = start_broker(self.conf, port=self.port, log_path=self.dir / "broker.log")

    def kill(self) -> None:
        from aaal_flight.ground.mosquitto import stop_broker
        if self.proc is not None:
            stop_broker(self.proc, kill=True)
            self.proc = None

    def overrides(self) -> list[str]:
        return ["ground.enabled=true", f"ground.port={self.port}", "ground.host=\"127.0.0.1\"",
                "ground.vehicle_id=\"faults\"", "ground.username=\"vehicle\"",
                f"ground.password_file=\"{self.dir / 'vehicle.password'}\"",
                "ground.reconnect_min_s=0.05", "ground.reconnect_max_s=0.5"]
