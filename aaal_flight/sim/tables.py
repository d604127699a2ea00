"""The thesis' tables as benchmark definitions: which scenario, which rows, the thesis values.

Table 1 (ideal sensing) compares the compensators PO, SHC, AHC; Table 2 (camera in the loop)
the estimator + compensator pairs AISE+PO, KF+PO, KF+SHC, KF+AHC. Each row is a sweep of
``carrier.omega_rad_s`` (:mod:`aaal_flight.sim.sweep`) on the row's scenario with
``controller.estimator.kind`` and ``controller.compensator.kind`` set; ω_phys is the limit of
the simulated vehicle on the scenario's circle, √(g·tan θ_max / R).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from aaal_flight.resources import shipped_dir

SCENARIO_DIR = shipped_dir("scenario")


@dataclass(frozen=True)
class TableRow:
    estimator: str
    compensator: str
    thesis_max_omega_rad_s: float | None  # None: the thesis has no such row
    thesis_landing_time_s: float | None
    overrides: tuple[str, ...] = ()  # scenario keys this row sets on top of the two kinds
    variant: str = ""  # a short name for a row whose overrides change the controller

    @property
    def label(self) -> str:
        base = f"{self.estimator.upper()}+{self.compensator.upper()}"
        return f"{base} ({self.variant})" if self.variant else base

    def settings(self) -> tuple[str, ...]:
        """The scenario overrides that make this row: its two kinds, then its own keys."""
        return (f'controller.estimator.kind="{self.estimator}"',
                f'controller.compensator.kind="{self.compensator}"', *self.overrides)


# Camera-aware acquisition (docs/control.md §9): watch, view limit (in synchronization too),
# heading on the wide image axis, fast ω start of the harmonic model, a converged estimate may
# carry 0.8 s. The harmonic feed-forward is not led by the estimator (lead_s = 0): the
# velocity layer's phase lead now leads every command past the PX4 attitude loop (§10);
# leading it twice over-leads (measured: 2.2 rad/s times out with lead_s 0.05 or 0.12).
ACQUISITION = ("controller.acquisition.enabled=true", "controller.acquisition.yaw_align=true",
               "controller.acquisition.view_limit_in_sync=true",
               "controller.estimator.harmonic.omega_fast_start=true",
               "controller.estimator.harmonic.lead_s=0.0",
               "controller.logic.max_meas_age_s=0.8")


@dataclass(frozen=True)
class TableSpec:
    number: int
    title: str
    scenario: Path
    rows: tuple[TableRow, ...]
    targets_max_omega_rad_s: tuple[float, ...]  # the targets, per row


TABLES: dict[int, TableSpec] = {
    1: TableSpec(1, "Table 1: adaptive controllers, ideal sensing, 1 m circle",
                 SCENARIO_DIR / "table1_ideal.toml",
                 (TableRow("ideal", "po", 0.8, 12.2), TableRow("ideal", "shc", 3.0, 11.13),
                  TableRow("ideal", "ahc", 3.0, 17.09)),
                 # issue 17's targets on the PX4 plant
                 (1.2, 3.0, 3.0)),
    2: TableSpec(2, "Table 2: filter + compensator, camera in the loop (30 Hz), 1 m circle",
                 SCENARIO_DIR / "table2_camera.toml",
                 (TableRow("aise", "po", 0.5, None), TableRow("kf", "po", 0.55, None),
                  TableRow("kf", "shc", 0.75, None), TableRow("kf", "ahc", 0.65, None),
                  # the delay-compensated estimators: the thesis has no such rows
                  TableRow("ca", "shc", None, None), TableRow("ca", "ahc", None, None),
                  TableRow("harmonic", "shc", None, None),
                  TableRow("harmonic", "ahc", None, None),
                  TableRow("harmonic", "shc", None, None, ACQUISITION, "acquisition"),
                  TableRow("harmonic", "ahc", None, None, ACQUISITION, "acquisition")),
                 # issue 17: the thesis rows at 2× the thesis, the acquisition rows 2.2
                 (1.0, 1.1, 1.5, 1.3, 2.2, 2.0, 2.2, 2.0, 2.2, 2.2)),
}
