"""aaal report --ulog: PX4's own log (the stub's ULog of its flight, read with pyulog) on the
flight log's time base by the logged PX4 clock offset."""

import json
import subprocess
import sys

import numpy as np
import pytest

from aaal_flight.follower.app import FlightApp
from aaal_flight.log import ulog_overlay
from aaal_flight.log.reader import iter_messages
from aaal_flight.log.ulog_overlay import overlay, read_ulog
from tests.aaal_flight.follower.stub_world import NOT_THE_WATCHDOG, in_process_world


@pytest.mark.slow
async def test_that_the_stubs_ulog_lines_up_with_the_flight_log(tmp_path):
    ulog_dir = tmp_path / "px4"
    async with in_process_world(*NOT_THE_WATCHDOG, ulog_dir=ulog_dir) as (cfg, follower):
        result = await FlightApp(cfg, log_dir=tmp_path / "logs").run()
    assert result.landed, result.reason
    log_dir = result.log_dir
    ulg = ulog_dir / "follower.ulg"
    ul = read_ulog(ulg)
    assert {"vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_local_position",
            "vehicle_status"} <= set(ul)
    assert 14 in set(ul["vehicle_status"]["nav_state"])  # OFFBOARD, as PX4 numbers it
    assert any("armed" in m for _, _, m in ul["_messages"])
    # the follower's own mocap pose is kept beside the flight (through the ingest checks)
    assert result.follower_mocap["logged"] > 100, result.follower_mocap
    assert result.follower_mocap["rejected"] == 0
    n_mocap = sum(1 for _ in iter_messages(log_dir, ["/follower/mocap"]))
    assert n_mocap == result.follower_mocap["logged"]
    assert n_mocap == sum(1 for _ in iter_messages(log_dir, ["/mocap/follower"]))
    png, stats = overlay(log_dir, ulg)
    assert png.exists()
    # EKF2's position (the stub's outdoor EKF2 is the truth) against the mocap's pose of the
    # follower (the truth, 5 ms late): on the logged offset they agree while it moves ~1 m/s
    assert stats["position_reference"] == "mocap", stats
    assert stats["position_rms_m"] < 0.05, stats
    # a log without the follower's mocap: against the app's position, said so
    real_mocap = ulog_overlay.follower_mocap
    ulog_overlay.follower_mocap = lambda d: None
    try:
        _, tel = overlay(log_dir, ulg, tmp_path / "tel")
    finally:
        ulog_overlay.follower_mocap = real_mocap
    assert tel["position_reference"] == "telemetry" and tel["position_rms_m"] < 0.05
    # the same files aligned with an offset 0.2 s off do not: the alignment is what makes it
    clock = [m.json() for m in iter_messages(log_dir, ["/px4/clock"])]
    assert clock and np.ptp([c["offset_s"] for c in clock]) < 0.01
    real = ulog_overlay.clock_offsets

    def shifted(d):
        t, off = real(d)
        return t, off + 0.2

    ulog_overlay.clock_offsets = shifted
    try:
        _, bad = overlay(log_dir, ulg, tmp_path / "bad")
    finally:
        ulog_overlay.clock_offsets = real
    assert bad["position_rms_m"] > 2 * stats["position_rms_m"]
    out = subprocess.run([sys.executable, "-m", "aaal_flight", "report", log_dir, "--ulog",
                          str(ulg), "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert any(p.endswith("px4_overlay.png") for p in json.loads(out.stdout))
