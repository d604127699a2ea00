"""Cell functions for the grid tests, importable by worker processes (local and Dask)."""

import os
import signal
import time
from pathlib import Path

from aaal_flight.sim.grid import Cell, run_cell

KILL_SEED = 2
KILL_OMEGA = 0.5
MARKERS_ENV = "AAAL_TEST_KILL_MARKERS"


def killing_cell(cell: Cell) -> dict:
    """The cell (``KILL_OMEGA``, ``KILL_SEED``) kills the process it runs in (a segfault, an
    OOM kill); every attempt leaves a marker file, so the test can count them."""
    if is_killer(cell):
        marker = Path(os.environ[MARKERS_ENV]) / f"{os.getpid()}-{time.monotonic_ns()}"
        marker.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return run_cell(cell)


def is_killer(cell: Cell) -> bool:
    return cell.seed == KILL_SEED and dict(cell.point)["carrier.omega_rad_s"] == KILL_OMEGA
