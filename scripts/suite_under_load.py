"""Run the test suite beside a busy process on each core: a verdict must not need an idle machine.

Starts ``--busy`` spinning processes (default: one per core), runs
``python -m pytest -q -p no:cacheprovider [PYTEST_ARGS]`` ``--runs`` times with them beside
it, stops them, and prints each run's summary line (passed, failed, errors, wall time);
``--json`` prints a list of objects with ``run``, ``exit_code``, ``passed``, ``failed``,
``errors``, ``skipped``, ``wall_s``, ``summary``. The exit code is 0 only if every run
passed. Everything after ``--`` goes to pytest (default: the whole suite). docs/testing.md.

    python scripts/suite_under_load.py --runs 3              # the whole suite, 3 times
    python scripts/suite_under_load.py --runs 1 -- tests/sim_stub -x
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPIN = "while True: pass"
_COUNT = re.compile(r"(\d+) (passed|failed|errors?|skipped|xfailed|xpassed|deselected)")


def parse_summary(text: str) -> dict[str, int | str]:
    """Counts from pytest's last summary line (``== 3 failed, 10 passed in 2.0s ==``)."""
    lines = [ln for ln in text.splitlines() if re.search(r"\b(passed|failed|error)", ln)
             and " in " in ln]
    last = lines[-1].strip("= ") if lines else ""
    out: dict[str, int | str] = {"passed": 0, "failed": 0, "errors": 0, "skipped": 0}
    for n, what in _COUNT.findall(last):
        key = "errors" if what.startswith("error") else what
        if key in out:
            out[key] = int(n)
    out["summary"] = last
    return out


def start_busy(n: int) -> list[subprocess.Popen]:
    """``n`` processes spinning at normal priority, each in its own process group."""
    return [subprocess.Popen([sys.executable, "-c", SPIN], start_new_session=True)
            for _ in range(n)]


def stop_busy(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)  # its own group, started above: only it
    for p in procs:
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    pytest_args: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, pytest_args = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="PYTEST_ARGS: after --, passed to pytest")
    ap.add_argument("--runs", type=int, default=3, help="how many times (default 3)")
    ap.add_argument("--busy", type=int, default=os.cpu_count() or 1,
                    help="spinning processes beside the suite (default: one per core)")
    ap.add_argument("--log", type=Path, metavar="PREFIX",
                    help="keep each run's output in PREFIX.N.log")
    ap.add_argument("--json", action="store_true", help="print a JSON list of the runs")
    args = ap.parse_args(argv)

    rows = []
    busy = start_busy(args.busy)
    try:
        for k in range(1, args.runs + 1):
            t0 = time.monotonic()
            proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p",
                                   "no:cacheprovider", *pytest_args], cwd=ROOT,
                                  capture_output=True, text=True, check=False)
            wall = time.monotonic() - t0
            if args.log:
                Path(f"{args.log}.{k}.log").write_text(proc.stdout + proc.stderr,
                                                       encoding="utf-8")
            row = {"run": k, "exit_code": proc.returncode, **parse_summary(proc.stdout),
                   "wall_s": round(wall, 1)}
            rows.append(row)
            if not args.json:
                print(f"run {k}: exit {proc.returncode}: {row['summary']}", flush=True)
    finally:
        stop_busy(busy)
    if args.json:
        print(json.dumps(rows, indent=1))
    return 0 if all(r["exit_code"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
