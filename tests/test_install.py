"""The wheel works outside the repository: built from this checkout, installed into a fresh
virtual environment in a temporary folder, its commands find the shipped scenarios and
configs by name (issue 23: no ``Path(__file__).parents[2]``)."""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A venv with only the built wheel of aaal in it; its dependencies come from this
    interpreter's site-packages through a .pth line (no download, no editable finder: a .pth
    line adds a folder, it does not run the .pth files inside it)."""
    tmp = tmp_path_factory.mktemp("install")
    wheels = tmp / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "--no-build-isolation", "-w", str(wheels), str(REPO)],
                   check=True, cwd=tmp, timeout=600)
    (wheel,) = wheels.glob("aaal-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=300)
    py = venv / "bin" / "python"
    purelib = subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()"
                              "['purelib'])"], check=True, capture_output=True, text=True
                             ).stdout.strip()
    # --force-reinstall: pip, run from this interpreter, sees the editable aaal of this
    # checkout and would skip the wheel; it leaves that one alone: "outside environment".
    # The .pth line comes after the install, for the same reason.
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--quiet",
                    "--no-deps", "--force-reinstall", str(wheel)], check=True, cwd=tmp,
                   timeout=600)
    deps = [sysconfig.get_paths()["purelib"], *site.getsitepackages()]
    Path(purelib, "_aaal_deps.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    return venv


def _run(venv: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(venv / "bin" / "aaal"), *args], cwd=cwd, env=env, text=True,
                          capture_output=True, timeout=600)


def test_that_the_installed_wheel_is_what_runs(installed: Path, tmp_path: Path) -> None:
    out = subprocess.run([str(installed / "bin" / "python"), "-c",
                          "import aaal_flight, sys; print(aaal_flight.__file__)"],
                         cwd=tmp_path, capture_output=True, text=True, check=True,
                         env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert Path(out.stdout.strip()).is_relative_to(installed)


def test_that_the_installed_aaal_simulates_a_shipped_scenario_by_name(
        installed: Path, tmp_path: Path) -> None:
    res = _run(installed, "sim", "quick", "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["landed"] is True


@pytest.mark.parametrize("args", [("table", "1", "--help"), ("dry-run", "--help"),
                                  ("--version",)])
def test_that_the_installed_commands_answer(installed: Path, tmp_path: Path,
                                           args: tuple[str, ...]) -> None:
    res = _run(installed, *args, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip()


def test_that_the_installed_package_ships_every_scenario_and_config(installed: Path) -> None:
    (data,) = installed.glob("lib/python*/site-packages/aaal_flight/_data")
    for kind in ("scenarios", "configs"):
        shipped = sorted(p.name for p in (data / kind).glob("*.toml"))
        assert shipped == sorted(p.name for p in (REPO / kind).glob("*.toml"))
        assert not (data / kind).is_symlink()
