"""Every config dataclass built from its own defaults passes its own load checks (bounds of
every default, ``__post_init__`` cross-checks): defaults that work together, in every package."""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
import typing

import pytest

from mocap.base.tomlconf import build

PACKAGES = ("aaal_flight", "mocap", "safety", "sim_stub")


def _config_classes() -> dict[str, type]:
    """Every dataclass named ``*Config`` in our packages, and the dataclasses they nest."""
    found: dict[str, type] = {}
    for root in PACKAGES:
        pkg = importlib.import_module(root)
        for info in pkgutil.walk_packages(pkg.__path__, root + "."):
            if info.name.endswith("__main__"):
                continue
            mod = importlib.import_module(info.name)
            for name, obj in vars(mod).items():
                if (isinstance(obj, type) and dataclasses.is_dataclass(obj)
                        and obj.__module__ == mod.__name__ and name.endswith("Config")):
                    found[f"{mod.__name__}.{name}"] = obj

    def nest(cls: type) -> None:
        for tp in typing.get_type_hints(cls).values():
            key = f"{getattr(tp, '__module__', '')}.{getattr(tp, '__name__', '')}"
            if isinstance(tp, type) and dataclasses.is_dataclass(tp) and key not in found:
                found[key] = tp
                nest(tp)

    for cls in list(found.values()):
        nest(cls)
    return found


CLASSES = _config_classes()


def test_that_the_search_finds_the_config_trees():
    assert {"aaal_flight.follower.config.FlightConfig", "aaal_flight.sim.scenario.ScenarioConfig",
            "safety.config.SafetyConfig", "aaal_flight.core.attitude_planner.VehicleModel"
            } <= set(CLASSES)


@pytest.mark.parametrize("name", sorted(CLASSES))
def test_that_the_defaults_pass_their_own_checks(name):
    build(CLASSES[name], {}, source=f"{name} defaults")
