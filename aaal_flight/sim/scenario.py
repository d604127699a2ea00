"""A simulation scenario: carrier, follower plant, start, wind, sensing and controller, from TOML.

One file fixes everything a landing depends on, so ``aaal sim FILE --seed N`` reproduces it.
Top-level tables (every key optional; defaults are the benchmark vehicle and a 1 m circle)::

    name, description, seed, physics_hz
    [carrier]     sim_stub.carrier.CarrierConfig
    [follower]    sim_stub.quadrotor.QuadrotorParams   (the plant)
    [start]       StartConfig                          (follower start relative to the pad)
    [wind]        sim_stub.wind.WindConfig
    [pad]         PadGeometryConfig                    (contact surfaces)
    [sensing]     SensingConfig                        (ideal | mocap | camera)
    [controller]  aaal_flight.core.config.ControllerConfig
    [safety]      SimSafetyConfig                      (supervisor in the loop, off by default)

The controller's ``[controller.vehicle]`` model may differ from the ``[follower]`` plant: that
is the mass / hover-thrust mismatch. The success definition is *not* here: it is fixed for the
benchmark (:mod:`aaal_flight.sim.success`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from aaal_flight.core.config import ControllerConfig
from aaal_flight.vision.detector import DetectorConfig
from mocap.base.tomlconf import apply_overrides, bounds, build, positive, read_toml
from mocap.scene.pad import CameraModel, PadLayout
from safety.config import SafetyConfig
from sim_stub.carrier import CarrierConfig
from sim_stub.quadrotor import QuadrotorParams
from sim_stub.wind import WindConfig


@dataclass(frozen=True)
class StartConfig:
    """The fixed start: hovering at rest, ``offset_enu_m`` from ``carrier.center_enu_m``
    (``relative_to = "center"``) or from the pad at the start time (``"pad"``).

    For a circle the centre is beside the pad (by the radius); a camera start needs the pad in
    view, hence ``"pad"`` with a small offset. With
    ``after_ramp`` the follower starts when the carrier's ω ramp has ended, so every landing
    faces the full ω from a standing start (landing time counts from there).
    """

    offset_enu_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw_rad: float = field(default=0.0, metadata=bounds(-3.1416, 3.1416))
    after_ramp: bool = True
    relative_to: Literal["center", "pad"] = "center"


@dataclass(frozen=True)
class PadGeometryConfig:
    """What the follower can touch: the pad disc on the carrier and the floor."""

    pad_radius_m: float = field(default=0.4, metadata=positive())  # the printed pad: ±0.41 m
    # the carrier's body footprint: below the pad top inside it is a collision
    carrier_radius_m: float = field(default=0.5, metadata=positive())
    floor_height_m: float = 0.0


@dataclass(frozen=True)
class CameraSensingConfig:
    """Vision in the loop: render the follower camera's view and run the app's detector.

    ``model`` is the camera (intrinsics, 640×480 by default, and its mounting: looking down),
    ``layout`` the printed pad, ``detector`` the app's detector settings.
    """

    blur: bool = True  # motion blur from the image motion of the pad during the exposure
    exposure_s: float = field(default=0.005, metadata=bounds(0.0, 0.1))
    noise_sigma_grey: float = field(default=2.0, metadata=bounds(0.0, 50.0))
    model: CameraModel = field(default_factory=CameraModel)
    layout: PadLayout = field(default_factory=PadLayout)
    detector: DetectorConfig = field(default_factory=DetectorConfig)


@dataclass(frozen=True)
class SensingConfig:
    """How the controller learns where the pad is (:mod:`aaal_flight.sim.sensing`).

    ``ideal``: exact pad position and velocity at every control step, no delay.
    ``mocap``: pad position at ``rate_hz``, taken ``latency_s`` before it arrives, with white
    noise ``noise_m`` per axis. ``camera``: rendered images at ``rate_hz`` through the app's
    ArUco detector, ``latency_s`` processing delay.
    """

    kind: Literal["ideal", "mocap", "camera"] = "ideal"
    rate_hz: float = field(default=120.0, metadata=bounds(1.0, 1000.0))
    latency_s: float = field(default=0.01, metadata=bounds(0.0, 1.0))
    noise_m: float = field(default=0.001, metadata=bounds(0.0, 1.0))
    camera: CameraSensingConfig = field(default_factory=CameraSensingConfig)


@dataclass(frozen=True)
class SimSafetyConfig:
    """The safety supervisor in the loop (``safety/``), off by default.

    When enabled, every controller command passes through :class:`safety.supervisor.Supervisor`
    before the plant sees it, as in flight; an action of LAND or KILL ends the landing as a
    safety abort. Its defaults are the arena's (3 m box, 35° tilt): set ``supervisor.fence``
    and ``supervisor.limits.tilt_max_deg`` for the scenario.
    """

    enabled: bool = False
    supervisor: SafetyConfig = field(default_factory=SafetyConfig)


@dataclass(frozen=True)
class ScenarioConfig:
    name: str = "unnamed"
    description: str = ""
    seed: int = field(default=0, metadata=bounds(0, 2**63 - 1))
    physics_hz: float = field(default=500.0, metadata=bounds(500.0, 20000.0))
    carrier: CarrierConfig = field(default_factory=CarrierConfig)
    follower: QuadrotorParams = field(default_factory=QuadrotorParams)
    start: StartConfig = field(default_factory=StartConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    pad: PadGeometryConfig = field(default_factory=PadGeometryConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    safety: SimSafetyConfig = field(default_factory=SimSafetyConfig)

    def __post_init__(self) -> None:
        if self.controller.rate_hz > self.physics_hz:
            raise ValueError(f"controller.rate_hz ({self.controller.rate_hz:g}) must not exceed "
                             f"physics_hz ({self.physics_hz:g})")


def _shc_frequency_field() -> str | None:
    """Name of the SHC config field holding the known harmonic frequencies, if any."""
    from aaal_flight.core.shc import SHCConfig
    for f in dataclasses.fields(SHCConfig):
        if f.name.startswith("omega") and f.name.endswith("rad_s"):
            return f.name
    return None


def known_carrier_frequencies(carrier: CarrierConfig) -> tuple[float, ...]:
    """The harmonics of the pad's acceleration (rad/s) for a periodic carrier, else ().

    A circle and a vertical heave move at ``omega_rad_s``; the figure-eight (lemniscate of
    Gerono, x = r sin φ, y = (r/2) sin 2φ) at ``omega_rad_s`` along x and twice it along y.
    """
    w = float(carrier.omega_rad_s)
    if w <= 0.0:
        return ()
    if carrier.kind in ("circle", "vertical"):
        return (w,)
    if carrier.kind == "figure_eight":
        return (w, 2.0 * w)
    return ()


def with_known_carrier_frequency(cfg: ScenarioConfig, table: dict[str, Any]) -> ScenarioConfig:
    """SHC is given the carrier's frequencies (as in the thesis, §3.3, where it knows ω) unless
    the scenario fixes them (:func:`known_carrier_frequencies`)."""
    name = _shc_frequency_field()
    known = known_carrier_frequencies(cfg.carrier)
    if not known or name is None:
        return cfg
    shc_table = (table.get("controller", {}).get("compensator", {}).get("shc", {}))
    if name in shc_table:
        return cfg
    shc = cfg.controller.compensator.shc
    current = getattr(shc, name)
    value: Any = known if isinstance(current, tuple) else known[0]
    shc = dataclasses.replace(shc, **{name: value})
    comp = dataclasses.replace(cfg.controller.compensator, shc=shc)
    ctl = dataclasses.replace(cfg.controller, compensator=comp)
    return dataclasses.replace(cfg, controller=ctl)


def scenario_from_table(table: dict[str, Any], source: str = "<scenario>") -> ScenarioConfig:
    """Build and check a scenario from a parsed TOML table (overrides already merged)."""
    cfg = build(ScenarioConfig, table, source=source)
    return with_known_carrier_frequency(cfg, table)


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> ScenarioConfig:
    """Read a scenario file with ``KEY=VALUE`` overrides (``--set carrier.omega_rad_s=1.2``)."""
    table = apply_overrides(read_toml(path), overrides or [])
    return scenario_from_table(table, source=str(path))


def with_overrides(cfg_table: dict[str, Any], overrides: list[str], source: str
                   ) -> ScenarioConfig:
    """Scenario from an already read table plus overrides (the sweep varies one key)."""
    return scenario_from_table(apply_overrides(cfg_table, overrides), source=source)
