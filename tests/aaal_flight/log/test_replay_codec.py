"""The replay's records carry a tick input and a measurement exactly (NaN, inf, None kept)."""

import json
import math

import numpy as np

from aaal_flight.core.types import FollowerState, TargetMeasurement
from aaal_flight.log.reader import iter_messages
from aaal_flight.log.replay import (
    decode_measurement,
    decode_tick,
    encode_measurement,
    encode_tick,
)
from aaal_flight.log.writer import FlightLog
from aaal_flight.loop.messages import LinkStatus, Setpoint, SourceStatus, TickInput


class _Res:  # the two fields of TickOutput the record keeps
    def __init__(self, sp):
        self.setpoint = sp

    @property
    def action(self):
        from safety.actions import Action
        return Action.NONE


def test_that_a_tick_input_survives_the_log_bit_for_bit(tmp_path):
    rng = np.random.default_rng(3)
    f = FollowerState(1.0 / 3.0, rng.normal(size=3), rng.normal(size=3),
                      np.array([math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0]))
    inp = TickInput(t_s=1.0 / 3.0, follower=f,
                    source=SourceStatus(t_pose_s=0.1 + 0.2, t_camera_s=None, t_marker_s=None),
                    link=LinkStatus(t_telemetry_s=0.3, battery_frac=math.nan, t_attitude_s=0.29,
                                    t_heartbeat_s=None, telemetry_tasks_ok=False),
                    measurements=(TargetMeasurement(0.29, np.array([math.inf, 1e-300, -0.0])),),
                    operator_commands=("hold",), t_landing_start_s=None,
                    own_mocap=(0.3 - 1e-9, np.array([0.5, 0.5, 0.5, 0.5])))
    sp = Setpoint(inp.t_s, np.array([1.0, 1e-17, 0.0, 0.0]), 0.5 + 1e-16)
    meas = TargetMeasurement(0.31, rng.normal(size=3), None)
    with FlightLog(tmp_path / "f") as log:
        log.record("/aaal/tick_input", inp.t_s, encode_tick(inp, _Res(sp)), "aaal.TickInput")
        log.record("/aaal/measurement", 0.32, encode_measurement(meas, 0.32), "aaal.Measurement")
    tick_msg, meas_msg = list(iter_messages(tmp_path / "f", ["/aaal/tick_input",
                                                             "/aaal/measurement"]))
    back = decode_tick(tick_msg.json())
    assert back.t_s == inp.t_s and back.follower.t_s == f.t_s
    for a, b in ((back.follower.p_enu_m, f.p_enu_m), (back.follower.q_wxyz, f.q_wxyz)):
        assert np.array_equal(a, b)
    assert back.source.t_camera_s is None and back.source.t_pose_s == 0.1 + 0.2
    assert math.isnan(back.link.battery_frac) and back.t_landing_start_s is None
    m0 = back.measurements[0].p_enu_m
    assert m0[0] == math.inf and m0[1] == 1e-300 and math.copysign(1, m0[2]) == -1
    assert back.operator_commands == ("hold",)
    # the vehicle streams each with its own time, and the follower's own mocap attitude
    lk = back.link
    assert (lk.t_attitude_s, lk.t_heartbeat_s, lk.telemetry_tasks_ok) == (0.29, None, False)
    assert back.own_mocap[0] == 0.3 - 1e-9 and np.array_equal(back.own_mocap[1], [0.5] * 4)
    assert tick_msg.json()["setpoint"]["thrust_norm"] == 0.5 + 1e-16
    m, t_now = decode_measurement(meas_msg.json())
    assert t_now == 0.32 and np.array_equal(m.p_enu_m, meas.p_enu_m) and m.v_enu_m_s is None


def test_that_a_flight_logged_before_a_newer_link_check_still_replays():
    # a log's vehicle link and bridge URLs (wildcard listeners, refused at load since issue 18
    # item 10) never reach the closed loop: the replay builds it from the loop's sections
    from dataclasses import asdict

    import pytest

    from aaal_flight.follower.config import load_flight_config
    from aaal_flight.log.replay import build_loop
    from mocap.base.tomlconf import ConfigError
    logged = asdict(load_flight_config("configs/dry_run.toml", [
        "controller.estimator.kind=aise", "landing.touchdown_thrust_frac=0.3"]))
    logged["vehicle"]["url"] = "udpin://0.0.0.0:14540"  # as a dry run logged it before
    logged["external_vision"]["bridge"]["px4_url"] = "udpin://0.0.0.0:14550"
    loop, cfg = build_loop({"config": json.loads(json.dumps(logged))}, [], "meta.json")
    assert cfg.controller.estimator.kind == "aise" and loop.touchdown_thrust_frac == 0.3
    # what the loop is built from is still checked
    with pytest.raises(ConfigError, match="kind"):
        build_loop({"config": {"controller": {"estimator": {"kind": "nope"}}}}, [], "meta.json")
