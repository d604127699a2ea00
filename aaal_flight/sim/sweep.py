"""The largest value of one scenario parameter at which the landing still succeeds.

Bisection between a confirmed success and a failure, down to a tolerance ``tol``. A value
*passes* only when the landing at it **and** the landing at its neighbour ``value − tol``
both succeed, so one lucky run cannot count (the two run in parallel, one per core). The
answer is the largest passing value found; a non-monotonic response (a band of failures below
a band of successes) is not searched for: the first confirmed pass/fail bracket is refined.

Each landing uses the scenario's seed (common random numbers across values), so the sweep is
reproducible.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from aaal_flight.sim.runner import SimResult, run_landing
from aaal_flight.sim.scenario import ScenarioConfig, scenario_from_table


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


def _land(scn: ScenarioConfig) -> SimResult:
    return run_landing(scn, record=False)


def default_jobs() -> int:
    return max(1, min(2, os.cpu_count() or 1))


class Evaluator:
    """Runs landings of ``table`` with ``param = value`` (cached), in a process pool."""

    def __init__(self, table: dict[str, Any], param: str, source: str,
                 pool: cf.Executor | None) -> None:
        self.table = table
        self.param = param
        self.source = source
        self.pool = pool
        self.cache: dict[float, Trial] = {}

    def scenario(self, value: float) -> ScenarioConfig:
        from mocap.base.tomlconf import apply_overrides
        return scenario_from_table(apply_overrides(self.table, [f"{self.param}={value!r}"]),
                                   source=f"{self.source} ({self.param}={value:g})")

    def run(self, values: Iterable[float]) -> list[Trial]:
        vals = [round(v, 9) for v in values]
        todo = [v for v in dict.fromkeys(vals) if v not in self.cache]
        scns = [self.scenario(v) for v in todo]  # config errors surface here, in this process
        if self.pool is None or len(todo) < 2:
            results = [_land(s) for s in scns]
        else:
            results = list(self.pool.map(_land, scns))
        for v, r in zip(todo, results, strict=True):
            self.cache[v] = Trial(v, r.landed, r.outcome.name.lower(), r.landing_time_s)
        return [self.cache[v] for v in vals]


def sweep(table: dict[str, Any], param: str, lo: float, hi: float, tol: float,
          source: str = "<scenario>", pool: cf.Executor | None = None,
          progress: Callable[[float, str], None] | None = None,
          evaluator: Evaluator | None = None) -> SweepResult:
    """Largest ``param`` in [lo, hi] whose landing and its ``param − tol`` neighbour succeed."""
    if not hi > lo:
        raise ValueError(f"--hi ({hi:g}) must be above --lo ({lo:g})")
    if not tol > 0.0:
        raise ValueError(f"--tol must be > 0, got {tol:g}")
    ev = evaluator if evaluator is not None else Evaluator(table, param, source, pool)
    rounds = max(1, math.ceil(math.log2((hi - lo) / tol)))
    done = 0

    def report(text: str) -> None:
        if progress is not None:
            progress(min(1.0, done / (rounds + 1)), text)

    def passes(v: float) -> bool:
        a, b = ev.run([v, max(lo, v - tol)])
        return a.landed and b.landed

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
            m = 0.5 * (a + b)
            report(f"{param} in [{a:.3g}, {b:.3g}] trying {m:.3g}")
            if passes(m):
                a = m
            else:
                b = m
            done += 1
        best = a
    done = rounds + 1
    report(f"{param} max {best if best is None else round(best, 4)}")
    t_best = ev.cache[round(best, 9)].landing_time_s if best is not None else None
    return SweepResult(param, lo, hi, tol, best, t_best, list(ev.cache.values()))


def progress_bar(stream) -> Callable[[float, str], None]:
    """A one-line progress bar on ``stream`` (stderr in the CLI)."""

    def show(frac: float, text: str) -> None:
        n = int(round(20 * frac))
        stream.write(f"\r[{'#' * n}{'-' * (20 - n)}] {100 * frac:3.0f}% {text:<50.50}")
        if frac >= 1.0:
            stream.write("\n")
        stream.flush()

    return show
