"""The stub's ULog is PX4's format: pyulog reads back every topic, field and log line."""

import numpy as np
from pyulog import ULog

from sim_stub.ulog import ULogWriter


def test_that_pyulog_reads_back_what_the_writer_wrote(tmp_path):
    path = tmp_path / "x.ulg"
    w = ULogWriter(path, t_start_us=5, info={"sys_name": "stub"})
    w.topics({"vehicle_attitude": [("float[4]", "q")],
              "vehicle_status": [("uint8_t", "nav_state"), ("bool", "failsafe")]})
    for k in range(20):
        w.data("vehicle_attitude", 1000 * k, 1.0, 0.0, 0.5 * k, -1.0)
    w.data("vehicle_status", 3000, 14, False)
    w.data("vehicle_status", 9000, 18, True)
    w.log(ord("4"), 9000, "offboard_loss: no setpoint for 0.5 s")
    w.close()
    u = ULog(str(path))
    assert u.msg_info_dict["sys_name"] == "stub" and u.start_timestamp == 5
    att = next(d for d in u.data_list if d.name == "vehicle_attitude").data
    assert list(att["timestamp"]) == [1000 * k for k in range(20)]
    assert np.allclose(att["q[2]"], [0.5 * k for k in range(20)]) and np.all(att["q[3]"] == -1)
    st = next(d for d in u.data_list if d.name == "vehicle_status").data
    assert list(st["nav_state"]) == [14, 18] and list(st["failsafe"]) == [0, 1]
    (msg,) = u.logged_messages
    assert msg.timestamp == 9000 and msg.message.startswith("offboard_loss")
    assert not u.file_corruption


def test_that_the_worlds_ulogs_close_into_files_pyulog_reads(tmp_path):
    from sim_stub.vehicle_config import default_configs
    from sim_stub.world import StubWorld

    world = StubWorld(default_configs(2))
    world.record_ulog(tmp_path)
    world.step(0.005, 0.005)  # one physics step: each recorder has its first sample
    world.close_ulogs()
    world.close_ulogs()  # closing twice is no error (stop() closes them too)
    assert world.recorders == {}
    for name in ("follower", "carrier"):
        assert not ULog(str(tmp_path / f"{name}.ulg")).file_corruption
