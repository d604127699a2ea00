"""How much of the machine others took while a run flew: the CPU beside this process tree.

A dry run is real time: the stub world, the ev-bridges and the app share the machine with
whatever else runs on it. The camera dry run takes about 1.4–1.6 of two cores here on its own
(docs/testing.md); when other work takes a core, the stub and the app fall behind, frames come
late and the supervisor aborts (CAMERA_COAST, POSE_LOST, LOOP_LATE). That is correct, but it
says nothing about whether the app lands, so a run is told apart by the load *beside* it:

    foreign = (machine busy time − this tree's CPU time) / wall time      [cores]

The machine's busy time is ``/proc/stat``'s first line (user, nice, system, irq, softirq and
steal, the time a hypervisor gave to other guests: on a shared VM that is load too, proc(5));
this tree's CPU is ``getrusage`` of this process and of its waited children (the stub world and
bridges are waited for before ``stop``). A slow app is *not* foreign load: a regression that
makes the app itself heavy does not excuse its run.

Linux only: elsewhere :func:`start` returns ``None`` and nothing is claimed.
"""

from __future__ import annotations

import os
import resource
import time
from dataclasses import asdict, dataclass
from pathlib import Path

PROC_STAT = Path("/proc/stat")
# /proc/stat's "cpu" columns counted as busy (proc(5)); guest time is already inside user
_BUSY = ("user", "nice", "system", "irq", "softirq", "steal")
_COLUMNS = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
# Cores others may take beside a real-time run before its verdict is flagged as saying little
# about the app. The camera dry run takes ~1.5 of two cores on its own; idle, others took 0.04
# and it landed; beside a process busy a quarter of the time others took 0.16 (it aborted,
# POSE_LOST) and 0.41 (it landed); one spinning process 0.60 and one per core 0.79 (both
# aborted). Past 0.1 a landing or not is the machine's luck (docs/testing.md, 24 Dec 2026).
FOREIGN_LOAD_CORES = 0.1


def busy_seconds(stat_text: str, ticks_per_s: float) -> float:
    """The machine's busy CPU seconds since boot, from the text of ``/proc/stat``."""
    for line in stat_text.splitlines():
        parts = line.split()
        if parts and parts[0] == "cpu":
            values = dict(zip(_COLUMNS, (int(v) for v in parts[1:]), strict=False))
            return sum(values.get(k, 0) for k in _BUSY) / ticks_per_s
    raise ValueError("no aggregate 'cpu' line in /proc/stat")


def _own_seconds() -> float:
    """CPU seconds (user + system) of this process and of every child it has waited for."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        total += r.ru_utime + r.ru_stime
    return total


@dataclass(frozen=True)
class MachineLoad:
    """Mean cores busy over one run: the whole machine, this tree, and the rest."""

    cores: int
    wall_s: float
    busy_cores: float
    own_cores: float

    @property
    def foreign_cores(self) -> float:
        # rusage and /proc/stat tick at different grains: a few hundredths either way
        return max(0.0, self.busy_cores - self.own_cores)

    @property
    def loaded(self) -> bool:
        """Others took more than a real-time run can spare (``FOREIGN_LOAD_CORES``)."""
        return self.foreign_cores > FOREIGN_LOAD_CORES

    def as_dict(self) -> dict:
        return {**asdict(self), "foreign_cores": self.foreign_cores}


@dataclass(frozen=True)
class LoadMeter:
    """A snapshot at the start of a run; :meth:`stop` gives the load since then."""

    t0_s: float
    busy0_s: float
    own0_s: float
    ticks_per_s: float

    def stop(self) -> MachineLoad | None:
        try:
            busy = busy_seconds(PROC_STAT.read_text(), self.ticks_per_s)
        except (OSError, ValueError):
            return None
        wall = max(time.monotonic() - self.t0_s, 1e-6)
        return MachineLoad(cores=os.cpu_count() or 1, wall_s=wall,
                           busy_cores=(busy - self.busy0_s) / wall,
                           own_cores=(_own_seconds() - self.own0_s) / wall)


def start() -> LoadMeter | None:
    """Start measuring; ``None`` where ``/proc/stat`` is not there to read (not Linux)."""
    try:
        hz = float(os.sysconf("SC_CLK_TCK"))
        busy = busy_seconds(PROC_STAT.read_text(), hz)
    except (OSError, ValueError, AttributeError):
        return None
    return LoadMeter(t0_s=time.monotonic(), busy0_s=busy, own0_s=_own_seconds(),
                     ticks_per_s=hz)
