"""The companion-computer files (deploy/): the systemd units pass systemd's own checks with
the restart policy a flight needs, and the container image's build steps hold against this
checkout (built and run for real where a Docker daemon is available)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from aaal_flight.cli import COMMANDS

REPO = Path(__file__).resolve().parents[1]
UNITS = REPO / "deploy" / "systemd"
DOCKERFILE = REPO / "deploy" / "Dockerfile"
AAAL = Path(sys.executable).parent / "aaal"


def _directives(text: str) -> dict[str, str]:
    return dict(re.findall(r"^(\w+)=(.*)$", text, flags=re.M))


@pytest.mark.parametrize("unit, restart", [("aaal-ev-bridge.service", "always"),
                                           ("aaal-fly.service", "no")])
def test_that_the_units_have_the_restart_policy_a_flight_needs(unit: str, restart: str) -> None:
    d = _directives((UNITS / unit).read_text())
    assert d["Restart"] == restart  # a crashed flight must never take off again by itself
    cmd = d["ExecStart"].split()
    assert cmd[0].endswith("/aaal") and cmd[1] in COMMANDS, cmd


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
@pytest.mark.parametrize("unit", sorted(p.name for p in UNITS.glob("*.service")))
def test_that_systemd_accepts_the_unit(unit: str, tmp_path: Path) -> None:
    # the unit as installed, with this environment's aaal where /opt/aaal/venv will be
    text = (UNITS / unit).read_text().replace("/opt/aaal/venv/bin/aaal", str(AAAL))
    (tmp_path / unit).write_text(text)
    res = subprocess.run(["systemd-analyze", "verify", str(tmp_path / unit)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and not res.stderr.strip(), res.stderr


def test_that_the_dockerfile_copies_what_exists_and_runs_a_real_command() -> None:
    text = DOCKERFILE.read_text()
    sources = [s for line in re.findall(r"^COPY (.+)$", text, flags=re.M)
               for s in line.split()[:-1]]
    assert sources
    for s in sources:
        assert (REPO / s).exists(), f"COPY {s}: not in the repository"
    # every package of the wheel and every folder the package data links to is copied
    for link in (REPO / "aaal_flight" / "_data").iterdir():
        target = link.resolve().relative_to(REPO).parts[0]
        assert target in sources, f"{link.name} → {target} is not copied"
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    extras = re.search(r"pip install [^']*'\.\[([\w,]+)\]'", text)
    assert extras and set(extras.group(1).split(",")) <= set(project["optional-dependencies"])
    py = re.search(r"^FROM python:(\d+)\.(\d+)", text, flags=re.M)
    assert py and (int(py.group(1)), int(py.group(2))) >= (3, 11)  # requires-python
    cmd = re.search(r'^CMD \["aaal", "([\w-]+)"', text, flags=re.M)
    assert cmd and cmd.group(1) in COMMANDS


def _docker_ok() -> bool:
    if shutil.which("docker") is None:
        return False
    return subprocess.run(["docker", "info"], capture_output=True, timeout=30).returncode == 0


@pytest.mark.skipif(not _docker_ok(), reason="no Docker daemon on this machine")
def test_that_the_image_builds_and_its_dry_run_lands() -> None:
    subprocess.run(["docker", "build", "-f", str(DOCKERFILE), "-t", "aaal-test", str(REPO)],
                   check=True, timeout=1800)
    res = subprocess.run(["docker", "run", "--rm", "aaal-test", "aaal", "dry-run", "--json",
                          "--no-report"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
