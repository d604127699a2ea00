"""The flight log (MCAP) survives a SIGKILL, marks a full disk as failed without raising, reads
back, and a file cut anywhere reads up to the cut and recovers into a valid MCAP."""

import errno
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from aaal_flight.log.reader import iter_messages, recover
from aaal_flight.log.writer import FLIGHT, FlightLog, read_events, read_ticks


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
    # a closed log is a whole, indexed MCAP that mcap's own (seeking) reader opens
    with (tmp_path / "f" / FLIGHT).open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert {"/aaal/tick", "/aaal/events", "/aaal/log"} <= topics
        assert summary.statistics.message_count > 0


def test_that_a_nonfinite_tick_value_is_null_and_reads_back_as_nan(tmp_path):
    with FlightLog(tmp_path / "f") as log:
        log.tick({"t_s": 0.0, "x": float("nan"), "t_pose_s": None})
        log.tick({"t_s": 0.01, "x": 1.0, "t_pose_s": 0.005})
    cols = read_ticks(tmp_path / "f")
    assert np.isnan(cols["x"][0]) and cols["x"][1] == 1.0 and np.isnan(cols["t_pose_s"][0])


def test_that_everything_handed_to_the_os_survives_a_sigkill(tmp_path):
    d = tmp_path / "killed"
    code = textwrap.dedent(f"""
        import sys, time
        from aaal_flight.log.writer import FlightLog
        log = FlightLog({str(d)!r}, fsync_period_s=60.0)
        for k in range(1000):
            log.tick({{"t_s": k * 0.01, "k": k}})
        log.event("written", 0.0, rows=1000)
        assert log.wait_written()  # the writer thread closed its chunk (every flush_period_s)
        print("ready", flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        os.kill(proc.pid, signal.SIGKILL)  # no close, no summary, no footer, no fsync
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
    (d / FLIGHT).symlink_to("/dev/full")  # every write: ENOSPC, as on a full disk
    log = FlightLog(d)
    for k in range(100):
        log.tick({"t_s": k * 0.01})  # must not raise into the control loop
    assert log.wait_written()
    assert log.failed is not None and "No space" in log.failed
    log.close()
    assert log.failed is not None and "No space" in log.failed
    assert log.lost_rows == 100 and log.rows == 0


def test_that_an_odd_event_field_is_written_as_text_and_the_log_goes_on(tmp_path):
    with FlightLog(tmp_path / "f") as log:
        log.event("odd", 0.0, where=Path("/x/y"), obj=object)
        log.tick({"t_s": 0.0})
    assert log.failed is None and log.rows == 1
    assert read_events(tmp_path / "f")[0]["where"] == "/x/y"


def _small_chunked_log(d: Path, n: int = 400) -> None:
    # a long flush period and small chunks: the chunks close by size, as in a long flight
    with FlightLog(d, flush_period_s=10.0, chunk_size_bytes=2048) as log:
        for k in range(n):
            log.tick({"t_s": k * 0.01, "k": k, "p_f_x": 0.1, "p_f_y": 0.2, "p_f_z": 0.3,
                      "q_f_w": 1.0, "q_f_x": 0.0, "q_f_y": 0.0, "q_f_z": 0.0})


def test_that_a_file_cut_anywhere_reads_to_its_last_whole_chunk_and_recovers(tmp_path):
    whole = tmp_path / "whole"
    _small_chunked_log(whole)
    data = (whole / FLIGHT).read_bytes()
    n_prev = 0
    cuts = sorted(set(range(0, len(data), max(1, len(data) // 97))) | {len(data) - 1, 8, 9})
    recovered_some = 0
    for cut in cuts:
        d = tmp_path / f"cut{cut}"
        d.mkdir()
        (d / FLIGHT).write_bytes(data[:cut])
        rows = [m.json()["k"] for m in iter_messages(d, ["/aaal/tick"])]
        assert rows == list(range(len(rows)))  # a prefix of what was written, in order
        assert len(rows) >= n_prev  # a longer file never reads less
        n_prev = len(rows)
        info = recover(d)
        assert info["cut"] is not None
        with (d / FLIGHT).open("rb") as fh:  # now valid: mcap's seeking reader opens it
            got = [m.log_time for _, ch, m in make_reader(fh).iter_messages()
                   if ch.topic == "/aaal/tick"]
        assert len(got) == len(rows)
        assert (d / (FLIGHT + ".cut")).stat().st_size == cut
        recovered_some += bool(rows)
    assert recovered_some > len(cuts) // 2 and n_prev > 300


def test_that_a_tick_row_is_copied_when_queued(tmp_path):
    row = {"t_s": 0.0, "x": 1.0}
    with FlightLog(tmp_path / "f") as log:
        log.tick(row)
        row["x"] = 2.0  # the caller reuses its dict: what was logged must not change
    assert read_ticks(tmp_path / "f")["x"][0] == 1.0


def _fd_path(fd: int) -> str:
    return os.readlink(f"/proc/self/fd/{fd}")


def test_that_a_failing_fsync_marks_the_log_failed(tmp_path):
    # Before (issue 18 item 15), 8 EIO fsyncs went by with log.failed still None.
    synced: list[str] = []

    def dying_card(fd: int) -> None:
        path = _fd_path(fd)
        synced.append(path)
        if path.endswith(FLIGHT):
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
    # flight.mcap is a FIFO nobody reads yet: opening and writing it blocks, as a stalled SD
    # card does. Before, the constructor opened the files on the caller's (the loop's) thread.
    d = tmp_path / "slow"
    d.mkdir()
    os.mkfifo(d / FLIGHT)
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
    with open(d / FLIGHT, "rb") as fifo:  # now a reader comes: the writer goes on
        assert returned, "FlightLog blocked its caller on a file that would not take writes"
        closer = threading.Thread(target=made[0].close)
        closer.start()
        data = fifo.read()
        closer.join(timeout=10.0)
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / FLIGHT).write_bytes(data)
    assert [m.json()["t_s"] for m in iter_messages(copy, ["/aaal/tick"])] == \
        [0.01 * k for k in range(10)]
