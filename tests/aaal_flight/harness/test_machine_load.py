"""The load meter that tells a dry run starved by other work from one the app failed."""

import subprocess
import sys

import pytest

from aaal_flight.harness import machine_load
from aaal_flight.harness.dry_run import DryRunResult
from aaal_flight.harness.machine_load import FOREIGN_LOAD_CORES, MachineLoad, busy_seconds

STAT = """cpu  100 20 30 4000 50 5 6 7 0 0
cpu0 50 10 15 2000 25 2 3 3 0 0
intr 1 2 3
"""
# spins until this child has used 0.5 s of CPU (not of wall time: a loaded machine only
# stretches it), says so, then waits to be told to end
SPIN = ("import sys, time\nwhile time.process_time() < 0.5: pass\n"
        "print('done', flush=True)\nsys.stdin.read()\n")


def test_that_busy_time_counts_user_nice_system_irq_softirq_and_steal_not_idle_or_iowait():
    assert busy_seconds(STAT, 100.0) == pytest.approx((100 + 20 + 30 + 5 + 6 + 7) / 100.0)
    with pytest.raises(ValueError):
        busy_seconds("cpu0 1 2 3 4\n", 100.0)


def _spinner() -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", SPIN], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "done"
    return p


@pytest.mark.skipif(machine_load.start() is None, reason="no /proc/stat here")
def test_that_a_waited_child_is_this_trees_load_and_an_unwaited_process_is_foreign():
    # a child that has spun and was waited for before the meter stops: this tree's own CPU
    meter = machine_load.start()
    p = _spinner()
    p.communicate("")
    own = meter.stop()
    assert own.own_cores * own.wall_s >= 0.45
    # a process still running when the meter stops (not waited for): somebody else's
    meter = machine_load.start()
    p = _spinner()
    other = meter.stop()
    p.communicate("")
    assert other.foreign_cores * other.wall_s >= 0.4, other
    assert other.own_cores * other.wall_s < 0.45


def test_that_a_dry_run_is_flagged_loaded_past_the_foreign_bound_only():
    flight = object()
    below = MachineLoad(cores=2, wall_s=10.0, busy_cores=1.5 + 0.99 * FOREIGN_LOAD_CORES,
                        own_cores=1.5)
    past = MachineLoad(cores=2, wall_s=10.0, busy_cores=1.5 + 1.01 * FOREIGN_LOAD_CORES,
                       own_cores=1.5)
    assert not DryRunResult(flight=flight, machine=None).loaded
    assert not DryRunResult(flight=flight, machine=below).loaded
    assert DryRunResult(flight=flight, machine=past).loaded
    assert past.loaded and not below.loaded  # one bound, for the dry run and the tests alike
    # a heavy app is not foreign load: its own cores never excuse its run
    heavy = MachineLoad(cores=2, wall_s=10.0, busy_cores=2.0, own_cores=2.0)
    assert not DryRunResult(flight=flight, machine=heavy).loaded
