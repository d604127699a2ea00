"""The flight log survives a SIGKILL, marks a full disk as failed without raising, reads back."""

import errno
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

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
        assert log.wait_written()  # the writer thread has handed every row to the OS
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
    assert log.wait_written()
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


def _fd_path(fd: int) -> str:
    return os.readlink(f"/proc/self/fd/{fd}")


def test_that_a_failing_fsync_marks_the_log_failed(tmp_path):
    # Before, 8 EIO fsyncs went by with log.failed still None.
    synced: list[str] = []

    def dying_card(fd: int) -> None:
        path = _fd_path(fd)
        synced.append(path)
        if path.endswith(("ticks.csv", "events.jsonl")):
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        os.fsync(fd)

    log = FlightLog(tmp_path / "f", meta={"a": 1}, fsync_period_s=0.05, fsync=dying_card)
    try:
        deadline = time.monotonic() + 10.0
        k = 0
        while log.failed is None and time.monotonic() < deadline:
            log.tick({"t_s": 0.01 * k})
            k += 1
            time.sleep(0.01)
        assert log.failed is not None and "Input/output error" in log.failed
        log.tick({"t_s": -1.0})
        assert log.lost_rows >= 1  # what comes after is counted, not silently dropped
    finally:
        log.close()
    # meta.json and the directory itself were fsynced when the log started
    assert str(tmp_path / "f" / "meta.json") in synced and str(tmp_path / "f") in synced


def test_that_no_write_blocks_the_callers_thread(tmp_path):
    # ticks.csv is a FIFO nobody reads yet: opening and writing it blocks, as a stalled SD card
    # does. Before, the constructor opened it on the caller's (the event loop's) thread.
    d = tmp_path / "slow"
    d.mkdir()
    os.mkfifo(d / "ticks.csv")
    made: list[FlightLog] = []

    def caller() -> None:
        log = FlightLog(d)
        for k in range(10):
            log.tick({"t_s": 0.01 * k})
        made.append(log)

    th = threading.Thread(target=caller, daemon=True)
    th.start()
    th.join(timeout=10.0)
    returned = not th.is_alive()
    with open(d / "ticks.csv") as fifo:  # now a reader comes: the writer goes on
        assert returned, "FlightLog blocked its caller on a file that would not take writes"
        made[0].close()
        text = fifo.read()
    assert text.splitlines()[0] == "t_s" and len(text.splitlines()) == 11

