"""The largest value of one scenario parameter at which the landing still succeeds.

A search between a confirmed success and a failure, down to a tolerance ``tol``. A value
*passes* only when the landing at it **and** the landing at its neighbour ``value − tol``
both succeed, so one lucky run cannot count. With ``k`` probes per round (``k`` = workers / 2,
at least 1) each round tries ``k`` values evenly inside the bracket, each with its neighbour,
``2k`` landings at once, and keeps the part between the last pass and the first failure: with
one probe (two workers) this is the bisection, with more the bracket shrinks ``k + 1``-fold per
round. The answer is the largest passing value found; a non-monotonic response (a band of
failures below a band of successes) is not searched for: the first confirmed pass/fail bracket
is refined. For a monotonic response the answers of different ``k`` agree within ``tol``.

Each landing uses the scenario's seed (common random numbers across values), so the sweep is
reproducible; landings run as cells of :func:`aaal_flight.sim.grid.run_cell` on any
:class:`~aaal_flight.sim.executor.Executor`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from aaal_flight.sim.executor import CellResult, Executor
from aaal_flight.sim.grid import Cell, check_cells, run_cell
from aaal_flight.sim.scenario import scenario_from_table


@dataclass(frozen=True)
class Trial:
    value: float
    landed: bool
    outcome: str
    landing_time_s: float | None


@dataclass
class SweepResult:
    param: str
    lo: float
    hi: float
    tol: float
    best_value: float | None  # None: not even ``lo`` passes
    landing_time_s: float | None  # of the landing at ``best_value``
    trials: list[Trial] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "param": self.param, "lo": self.lo, "hi": self.hi, "tol": self.tol,
            "max_value": self.best_value, "landing_time_s": self.landing_time_s,
            "trials": [t.__dict__ for t in sorted(self.trials, key=lambda t: t.value)],
        }


class CellFailed(RuntimeError):
    """A landing of the sweep could not be run (its error, or a worker that died twice)."""


class Evaluator:
    """Runs landings of ``table`` with ``param = value`` (cached), on ``executor`` (None: in
    this process)."""

    def __init__(self, table: dict[str, Any], param: str, source: str,
                 executor: Executor | None) -> None:
        self.table = table
        self.param = param
        self.source = source
        self.executor = executor
        self.cache: dict[float, Trial] = {}
        self._seed: int | None = None

    @property
    def workers(self) -> int:
        return 1 if self.executor is None else self.executor.workers

    def cell(self, value: float) -> Cell:
        if self._seed is None:  # every landing of the sweep uses the scenario's seed
            self._seed = scenario_from_table(self.table, source=self.source).seed
        return Cell(self.table, self.source, ((self.param, value),), self._seed)

    def run(self, values: Iterable[float]) -> list[Trial]:
        vals = [round(v, 9) for v in values]
        todo = [v for v in dict.fromkeys(vals) if v not in self.cache]
        cells = [self.cell(v) for v in todo]
        check_cells(cells)  # config errors surface here, in this process
        if self.executor is None:
            results = [CellResult(i, run_cell(c)) for i, c in enumerate(cells)]
        else:
            results = self.executor.map(run_cell, cells)
        for v, r in zip(todo, results, strict=True):
            if not r.ok:
                raise CellFailed(f"{self.param}={v:g}: {r.error}")
            row = r.value
            self.cache[v] = Trial(v, row["landed"], row["outcome"], row["landing_time_s"])
        return [self.cache[v] for v in vals]


def sweep(table: dict[str, Any], param: str, lo: float, hi: float, tol: float,
          source: str = "<scenario>", executor: Executor | None = None,
          progress: Callable[[float, str], None] | None = None,
          evaluator: Evaluator | None = None, points: int | None = None) -> SweepResult:
    """Largest ``param`` in [lo, hi] whose landing and its ``param − tol`` neighbour succeed.

    ``points``: values probed per round (default: half the executor's workers, at least 1).
    """
    if not hi > lo:
        raise ValueError(f"--hi ({hi:g}) must be above --lo ({lo:g})")
    if not tol > 0.0:
        raise ValueError(f"--tol must be > 0, got {tol:g}")
    ev = evaluator if evaluator is not None else Evaluator(table, param, source, executor)
    k = max(1, points if points is not None else ev.workers // 2)
    rounds = max(1, math.ceil(math.log((hi - lo) / tol) / math.log(k + 1)))
    done = 0

    def report(text: str) -> None:
        if progress is not None:
            progress(min(1.0, done / (rounds + 1)), text)

    report(f"{param} in [{lo:g}, {hi:g}]")
    # bracket: lo (with its neighbour lo + tol as the confirmation) and hi
    t_lo, t_lo2, t_hi, t_hi2 = ev.run([lo, lo + tol, hi, hi - tol])
    done += 1
    if t_hi.landed and t_hi2.landed:
        best = hi
    elif not (t_lo.landed and t_lo2.landed):
        best = None
    else:
        a, b = lo, hi
        while b - a > tol:
            # no more probes than the bracket has tolerance steps inside it
            n = max(1, min(k, int((b - a) / tol) - 1))
            probes = [a + (b - a) * j / (n + 1) for j in range(1, n + 1)]
            report(f"{param} in [{a:.3g}, {b:.3g}] trying "
                   + ", ".join(f"{m:.3g}" for m in probes))
            trials = ev.run([v for m in probes for v in (m, max(lo, m - tol))])
            passed = [trials[2 * j].landed and trials[2 * j + 1].landed for j in range(n)]
            first_fail = next((j for j, ok in enumerate(passed) if not ok), None)
            if first_fail is None:
                a = probes[-1]
            else:
                b = probes[first_fail]
                if first_fail > 0:
                    a = probes[first_fail - 1]
            done += 1
        best = a
    done = rounds + 1
    report(f"{param} max {best if best is None else round(best, 4)}")
    t_best = ev.cache[round(best, 9)].landing_time_s if best is not None else None
    return SweepResult(param, lo, hi, tol, best, t_best, list(ev.cache.values()))
