"""The flight app and the simulator close the loop through the same tick: one recorded input
sequence, fed through the app's path (telemetry, the source's status, the operator queue, the
pump's measurements) and through the simulator's path, gives identical setpoints."""

from __future__ import annotations

import asyncio
import dataclasses
from pathlib import Path

import numpy as np

from aaal_flight.follower.app import FlightApp
from aaal_flight.follower.config import FlightConfig
from aaal_flight.loop.build import make_controller
from aaal_flight.loop.messages import SourceStatus, TickInput, TickOutput
from aaal_flight.loop.tick import ClosedLoop
from aaal_flight.sim import runner
from aaal_flight.sim.scenario import load_scenario
from safety.actions import Action
from safety.supervisor import Supervisor

ROOT = Path(__file__).resolve().parents[3]
QUICK = ROOT / "scenarios" / "quick.toml"
SAFETY = ["safety.enabled=true", "safety.supervisor.limits.tilt_max_deg=50.0",
          "safety.supervisor.limits.thrust_max_norm=1.0"]
HOLD_AT, RESUME_AT = 150, 200  # ticks at which the operator asks to hold, then to resume


def record_simulated_landing(monkeypatch) -> tuple[list[TickInput], list[TickOutput]]:
    """The simulator's ticks of one landing with the supervisor in the loop (ideal sensing:
    converged at the first tick, where the supervisor engages, as the app's first tick)."""
    inputs: list[TickInput] = []
    outputs: list[TickOutput] = []

    class Recording(ClosedLoop):
        def step(self, inp: TickInput) -> TickOutput:
            if len(inputs) == HOLD_AT:
                inp = dataclasses.replace(inp, operator_commands=("resume", "hold"))
            elif len(inputs) == RESUME_AT:
                inp = dataclasses.replace(inp, operator_commands=("start_landing",))
            out = super().step(inp)
            inputs.append(inp)
            outputs.append(out)
            return out

    monkeypatch.setattr(runner, "ClosedLoop", Recording)
    res = runner.run_landing(load_scenario(QUICK, SAFETY))
    assert res.landed
    return inputs, outputs


class RecordedSource:
    """The pose source's side of the recording: its status at each tick."""

    def __init__(self) -> None:
        self.now = SourceStatus()

    def status(self) -> SourceStatus:
        return self.now


def test_that_the_app_path_and_the_sim_path_give_identical_setpoints(monkeypatch, tmp_path):
    inputs, sim_out = record_simulated_landing(monkeypatch)
    scn = load_scenario(QUICK, SAFETY)
    app = FlightApp(FlightConfig(controller=scn.controller, safety=scn.safety.supervisor),
                    log_dir=tmp_path, operator_queue=asyncio.Queue())
    source = RecordedSource()
    app.source = source  # type: ignore[assignment]
    app._t_landing_start = inputs[0].t_s  # offboard: the landing sequence begins
    tel = app.link.telemetry
    tel.armed = tel.connected = True
    # the telemetry is fed by hand below: no link tasks run, none died
    monkeypatch.setattr(app.link, "telemetry_tasks_alive", lambda: True)
    app_out: list[TickOutput] = []
    for inp in inputs:
        for meas in inp.measurements:  # the pump delivers them as they arrive
            app.loop.measure(meas, t_now_s=inp.t_s)
        f = inp.follower
        tel.p_enu_m, tel.v_enu_m_s, tel.q_wxyz = f.p_enu_m, f.v_enu_m_s, f.q_wxyz
        tel.t_position_s = tel.t_attitude_s = inp.link.t_telemetry_s
        tel.t_heartbeat_s = tel.t_flight_mode_s = inp.t_s
        tel.battery_frac = inp.link.battery_frac
        source.now = inp.source
        for c in inp.operator_commands:
            app._operator_queue.put_nowait(c)
        fl = app.flight_loop  # the app's control loop: its input, then the same tick
        app_out.append(app.loop.step(fl.tick_input(inp.t_s, fl.operator_commands())))

    assert len(app_out) == len(sim_out) > RESUME_AT
    for a, s in zip(app_out, sim_out, strict=True):
        assert a.setpoint is not None and s.setpoint is not None
        assert a.setpoint.t_s == s.setpoint.t_s
        np.testing.assert_array_equal(a.setpoint.q_wxyz, s.setpoint.q_wxyz)
        assert a.setpoint.thrust_norm == s.setpoint.thrust_norm
        assert a.action is s.action and a.touchdown == s.touchdown
    # the recording covers what differed between the two paths before they shared the tick:
    # the supervisor engaged from the first tick, an operator hold and its release, and the
    # touchdown's level set-down at q = 2
    assert all(s.supervisor is not None for s in sim_out)
    assert sim_out[HOLD_AT].action is Action.HOLD and sim_out[RESUME_AT].action < Action.HOLD
    assert sim_out[-1].touchdown and not any(s.touchdown for s in sim_out[:-1])
    hover = scn.controller.vehicle.hover_thrust_norm
    assert sim_out[-1].command.thrust_norm == hover * app.cfg.landing.touchdown_thrust_frac


def test_that_the_sim_path_replayed_gives_the_setpoints_the_simulator_flew(monkeypatch):
    """The recording is the simulator's own: replayed through a fresh tick, the same."""
    inputs, sim_out = record_simulated_landing(monkeypatch)
    scn = load_scenario(QUICK, SAFETY)
    loop = ClosedLoop(make_controller(scn.controller), Supervisor(scn.safety.supervisor))
    for inp, s in zip(inputs, sim_out, strict=True):
        r = loop.step(inp)
        np.testing.assert_array_equal(r.setpoint.q_wxyz, s.setpoint.q_wxyz)
        assert r.setpoint.thrust_norm == s.setpoint.thrust_norm
