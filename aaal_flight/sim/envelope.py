"""The plant envelope: the nominal follower and its corners, as scenario overrides (issue 17).

Each corner moves one plant parameter to one end of its range, unknown to the controller
(``[controller.vehicle]`` keeps the nominal model): PX4's attitude P (``MC_ROLL_P`` and
``MC_PITCH_P``) 4 and 8, the motor lag 20 and 80 ms, the MAVLink setpoint delay 0 and 25 ms,
the real mass ±25 % (same rotors: the real hover thrust moves with the mass), the hover thrust
±15 % (same mass: other props or a sagging battery), the EKF lag 0 and 30 ms; plus one combined
corner with the worst of each (P 4, 80 ms motors, 25 ms delay, +25 % mass, 30 ms EKF lag).

:func:`corners` turns a scenario into ``(name, overrides)`` pairs that ``--set`` would accept;
:func:`run_envelope` sweeps a table row on every corner (aaal table --envelope).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from aaal_flight.sim.scenario import ScenarioConfig

NOMINAL = "nominal"


def corners(scn: ScenarioConfig) -> list[tuple[str, tuple[str, ...]]]:
    """The envelope of ``scn``'s follower: the nominal first, then every corner."""
    f = scn.follower
    m, h = f.mass_kg, f.hover_thrust_norm

    def p(v: float) -> tuple[str, ...]:
        return (f"follower.px4.mc_roll_p={v!r}", f"follower.px4.mc_pitch_p={v!r}")

    def mass(k: float) -> tuple[str, ...]:
        return (f"follower.mass_kg={m * k!r}", f"follower.hover_thrust_norm={h * k!r}")

    def hover(k: float) -> tuple[str, ...]:
        return (f"follower.hover_thrust_norm={h * k!r}",)

    return [
        (NOMINAL, ()),
        ("att_p_4", p(4.0)), ("att_p_8", p(8.0)),
        ("motor_20ms", ("follower.thrust_tau_s=0.02",)),
        ("motor_80ms", ("follower.thrust_tau_s=0.08",)),
        ("delay_0ms", ("follower.link.setpoint_delay_s=0.0",)),
        ("delay_25ms", ("follower.link.setpoint_delay_s=0.025",)),
        ("mass_+25%", mass(1.25)), ("mass_-25%", mass(0.75)),
        ("hover_+15%", hover(1.15)), ("hover_-15%", hover(0.85)),
        ("ekf_0ms", ("follower.link.ekf_lag_s=0.0",)),
        ("ekf_30ms", ("follower.link.ekf_lag_s=0.03",)),
        ("combined", (*p(4.0), "follower.thrust_tau_s=0.08",
                      "follower.link.setpoint_delay_s=0.025", *mass(1.25),
                      "follower.link.ekf_lag_s=0.03")),
    ]


@dataclass(frozen=True)
class CornerResult:
    name: str
    max_omega_rad_s: float | None
    landing_time_s: float | None


@dataclass(frozen=True)
class EnvelopeResult:
    corners: tuple[CornerResult, ...]

    @property
    def nominal(self) -> CornerResult:
        return next(c for c in self.corners if c.name == NOMINAL)

    @property
    def worst(self) -> CornerResult:
        """The corner with the lowest max ω (None — nothing lands — is lowest)."""
        others = [c for c in self.corners if c.name != NOMINAL] or list(self.corners)
        return min(others, key=lambda c: -1.0 if c.max_omega_rad_s is None
                   else c.max_omega_rad_s)

    def to_json(self) -> dict[str, Any]:
        w = self.worst
        return {
            "envelope_worst_omega_rad_s": w.max_omega_rad_s,
            "envelope_worst_corner": w.name,
            "envelope": {c.name: {"max_omega_rad_s": c.max_omega_rad_s,
                                  "landing_time_s": c.landing_time_s}
                         for c in self.corners},
        }


def run_envelope(table: dict[str, Any], scn: ScenarioConfig, lo: float, hi: float, tol: float,
                 source: str, executor: Any = None,
                 progress: Callable[[float, str], None] | None = None,
                 nominal: CornerResult | None = None) -> EnvelopeResult:
    """Sweep ``carrier.omega_rad_s`` of ``table`` on every corner of ``scn``'s follower, on
    ``executor`` (aaal_flight.sim.executor; None: here); ``nominal``, when given, is the row's
    own sweep and is not run again."""
    from aaal_flight.sim.sweep import sweep
    from mocap.base.tomlconf import apply_overrides

    out = []
    for name, overrides in corners(scn):
        if name == NOMINAL and nominal is not None:
            out.append(nominal)
            continue
        res = sweep(apply_overrides(table, list(overrides)), "carrier.omega_rad_s", lo, hi, tol,
                    source=f"{source} [{name}]", executor=executor, progress=progress)
        out.append(CornerResult(name, res.best_value, res.landing_time_s))
    return EnvelopeResult(tuple(out))


def row_landings(table: dict[str, Any], max_omega_rad_s: float | None,
                 thesis_omega_rad_s: float | None, source: str) -> dict[str, Any]:
    """A table row's landing figures besides its max ω: the touchdown closing speed at the
    max ω (``touchdown_vz_m_s``, relative to the pad, negative down) and the landing time at
    the thesis' ω (``landing_time_at_thesis_omega_s``; None when it does not land there)."""
    from aaal_flight.sim.runner import run_landing
    from aaal_flight.sim.scenario import scenario_from_table
    from mocap.base.tomlconf import apply_overrides

    def land(w: float):
        t = apply_overrides(table, [f"carrier.omega_rad_s={w!r}"])
        return run_landing(scenario_from_table(t, source=f"{source} (ω={w:g})"))

    out: dict[str, Any] = {"touchdown_vz_m_s": None, "landing_time_at_thesis_omega_s": None}
    if max_omega_rad_s is not None:
        out["touchdown_vz_m_s"] = land(max_omega_rad_s).touchdown_vz_m_s
    if thesis_omega_rad_s is not None:
        out["landing_time_at_thesis_omega_s"] = land(thesis_omega_rad_s).landing_time_s
    return out
