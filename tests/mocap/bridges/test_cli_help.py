"""Every mocap command answers --help and refuses a bad config key with the key's name."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("module", ["mocap.bridges.natnet", "mocap.bridges.replay"])
def test_that_the_command_has_help(module: str) -> None:
    r = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 0 and "usage:" in r.stdout and "--json" in r.stdout


@pytest.mark.parametrize("module, extra", [("mocap.bridges.natnet", []),
                                           ("mocap.bridges.replay", ["play", "x.jsonl"])])
def test_that_a_bad_override_is_refused_with_its_key(module: str, extra: list[str]) -> None:
    r = subprocess.run([sys.executable, "-m", module, *extra, "--set", "zenoh.mdoe=peer"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "zenoh.mdoe" in r.stderr
