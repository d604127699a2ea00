"""The flight log survives a SIGKILL, marks a full disk as failed without raising, reads back."""

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np

from aaal_flight.log.writer import FlightLog, read_events, read_ticks


def test_that_rows_and_events_read_back_with_vector_columns(tmp_path):
    with FlightLog(tmp_path / "f", meta={"scenario": "x"}) as log:
        for k in range(5):
            log.tick({"t_s": 0.01 * k, "q": k % 2, "e_p_x": 0.1 * k, "action": "NONE"})
        log.event("mode", 0.02, q_from=0, q_to=1, e_p=np.array([0.1, np.nan, 0.0]))
    cols = read_ticks(tmp_path / "f")
    assert np.allclose(cols["e_p_x"], [0.0, 0.1, 0.2, 0.3, 0.4])
    assert list(cols["action"]) == ["NONE"] * 5
    ev = read_events(tmp_path / "f")
    assert ev[0]["kind"] == "mode" and ev[0]["e_p"] == [0.1, "nan", 0.0]


def test_that_everything_written_before_a_sigkill_survives(tmp_path):
    d = tmp_path / "killed"
    code = textwrap.dedent(f"""
        import sys, time
        from aaal_flight.log.writer import FlightLog
        log = FlightLog({str(d)!r}, fsync_period_s=60.0)
        for k in range(1000):
            log.tick({{"t_s": k * 0.01, "k": k}})
        log.event("written", 0.0, rows=1000)
        print("ready", flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        os.kill(proc.pid, signal.SIGKILL)  # no close, no flush, no fsync
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    cols = read_ticks(d)
    assert len(cols["k"]) == 1000 and cols["k"][-1] == 999
    assert read_events(d)[-1]["rows"] == 1000


def test_that_a_full_disk_marks_the_log_failed_and_never_raises(tmp_path):
    d = tmp_path / "full"
    d.mkdir()
    (d / "ticks.csv").symlink_to("/dev/full")  # every write: ENOSPC, as on a full disk
    log = FlightLog(d)
    for k in range(100):
        log.tick({"t_s": k * 0.01})  # must not raise into the control loop
    assert log.failed is not None and "No space" in log.failed
    assert log.lost_rows == 100 and log.rows == 0
    log.close()


def test_that_an_odd_event_field_is_written_as_text_and_the_log_goes_on(tmp_path):
    from pathlib import Path
    with FlightLog(tmp_path / "f") as log:
        log.event("odd", 0.0, where=Path("/x/y"), obj=object)
        log.tick({"t_s": 0.0})
    assert log.failed is None and log.rows == 1
    assert read_events(tmp_path / "f")[0]["where"] == "/x/y"
