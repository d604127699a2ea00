"""Who may import whom (DESIGN.md's layout, the README's layout table), checked on the source.

Every import counts, also one inside a function (a lazy import is still a dependency).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("aaal_flight", "mocap", "safety", "sim_stub")
# what a pure part never touches: clocks, threads, sockets, event loops, global randomness,
# and the libraries of the edges
IMPURE = ("asyncio", "socket", "time", "threading", "random", "zenoh", "mavsdk", "pymavlink",
          "aiomqtt", "paho", "cv2", "subprocess")
# the rooms of aaal_flight a pure part may import, per pure room
PURE_ROOMS = {
    "aaal_flight.estimation": ("aaal_flight.estimation", "mocap.base"),
    # the core takes an estimator, it never builds one: the estimators' types and config only
    "aaal_flight.core": ("aaal_flight.core", "aaal_flight.estimation.types",
                         "aaal_flight.estimation.config", "mocap.base", "mocap.scene"),
    "aaal_flight.loop": ("aaal_flight.loop", "aaal_flight.core", "aaal_flight.estimation",
                         "mocap.base", "safety"),
    "safety": ("safety",),
}
# the stand-in world is imported only where it is closed with the controller: the simulator
# and the dry-run / fault-matrix harness (never the core or the flight path)
SIM_STUB_USERS = ("aaal_flight.sim", "aaal_flight.harness")


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    pkg = _module(path) if path.name == "__init__.py" else _module(path).rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            names |= {f"{base}.{a.name}" for a in node.names} | {base}
    return names


def _within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _violations(module: str, names: set[str]) -> list[str]:
    ours = {n for n in names if _within(n, OURS)}
    bad: list[str] = []
    top = module.split(".")[0]
    if top == "mocap":
        bad += [n for n in ours if not _within(n, ("mocap",))]
    elif top == "sim_stub":
        bad += [n for n in ours if not _within(n, ("mocap", "sim_stub"))]
    elif top == "aaal_flight" and not _within(module, SIM_STUB_USERS):
        bad += [n for n in ours if _within(n, ("sim_stub",))]
    for room, allowed in PURE_ROOMS.items():
        if _within(module, (room,)):
            bad += [n for n in ours if not _within(n, allowed)]
            bad += [n for n in names if _within(n, IMPURE)]
    return sorted(set(bad))


SOURCES = sorted(p for pkg in OURS for p in (ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_that_the_module_imports_only_what_its_layer_may(path):
    module = _module(path)
    assert _violations(module, _imports(path)) == [], f"{module} breaks the layering"


def test_that_the_rules_catch_a_cycle_and_an_edge_in_the_core():
    # the shapes this test exists for: core and estimation importing each other, a pure part
    # reading a clock, the flight path importing the stand-in world
    assert _violations("aaal_flight.estimation.kf", {"aaal_flight.core.types"})
    assert _violations("aaal_flight.core.controller", {"aaal_flight.estimation.kf"})
    assert _violations("aaal_flight.core.controller", {"time"})
    assert _violations("aaal_flight.loop.tick", {"aaal_flight.edges.vehicle_link"})
    assert _violations("aaal_flight.follower.app", {"sim_stub.quadrotor"})
    assert _violations("mocap.streams.zenoh_io", {"safety.actions"})
    assert _violations("sim_stub.world", {"aaal_flight.core.types"})
    assert not _violations("aaal_flight.sim.runner", {"sim_stub.quadrotor", "safety"})
