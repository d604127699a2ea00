"""Every mocap command answers --help and refuses a bad config key with the key's name."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("argv", [["-m", "mocap.bridges.natnet"], ["-m", "mocap.bridges.replay"],
                                  ["-m", "aaal_flight", "mocap-bridge", "natnet"],
                                  ["-m", "aaal_flight", "mocap-bridge", "ros2"],
                                  ["-m", "aaal_flight", "mocap-bridge", "vicon"],
                                  ["-m", "aaal_flight", "mocap-status"]])
def test_that_the_command_has_help(argv: list[str]) -> None:
    r = subprocess.run([sys.executable, *argv, "--help"], capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 0 and "usage:" in r.stdout and "--json" in r.stdout


@pytest.mark.parametrize("module, extra", [("mocap.bridges.natnet", []),
                                           ("mocap.bridges.replay", ["play", "x.jsonl"])])
def test_that_a_bad_override_is_refused_with_its_key(module: str, extra: list[str]) -> None:
    r = subprocess.run([sys.executable, "-m", module, *extra, "--set", "zenoh.mdoe=peer"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "zenoh.mdoe" in r.stderr


@pytest.mark.parametrize("bridge", ["natnet", "ros2", "vicon"])
def test_that_aaal_mocap_bridge_refuses_a_bad_key(bridge: str, tmp_path) -> None:
    cfg = tmp_path / "b.toml"
    cfg.write_text("[zenoh]\nmdoe = \"peer\"\n")
    r = subprocess.run([sys.executable, "-m", "aaal_flight", "mocap-bridge", bridge, str(cfg)],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "b.toml" in r.stderr and "mdoe" in r.stderr


@pytest.mark.parametrize("name", ["natnet", "ros2", "vicon"])
def test_that_the_shipped_bridge_configs_load(name: str) -> None:
    from pathlib import Path

    from mocap.base.tomlconf import load
    from mocap.bridges.natnet import BridgeConfig
    from mocap.bridges.ros2 import Ros2BridgeConfig
    from mocap.bridges.vicon import ViconBridgeConfig
    cls = {"natnet": BridgeConfig, "ros2": Ros2BridgeConfig, "vicon": ViconBridgeConfig}[name]
    path = Path(__file__).resolve().parents[3] / "configs" / "bridges" / f"{name}.toml"
    cfg = load(cls, path)
    assert cfg.bridge_name == name
