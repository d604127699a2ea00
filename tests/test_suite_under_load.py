"""scripts/suite_under_load.py: the summary parser and the busy processes it starts and stops."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "suite_under_load.py"
spec = importlib.util.spec_from_file_location("suite_under_load", SCRIPT)
sul = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sul)


def test_that_the_summary_line_is_read():
    out = sul.parse_summary("....\nFAILED x\n== 2 failed, 1021 passed, 3 skipped, 1 error in "
                            "601.2s (0:10:01) ==\n")
    assert (out["failed"], out["passed"], out["skipped"], out["errors"]) == (2, 1021, 3, 1)
    assert sul.parse_summary("no tests ran in 0.01s")["passed"] == 0


def test_that_the_busy_processes_spin_and_are_stopped():
    procs = sul.start_busy(2)
    try:
        assert all(p.poll() is None for p in procs)
    finally:
        sul.stop_busy(procs)
    assert all(p.poll() is not None for p in procs)
