"""Carrier flight against the stub carrier (system 2), flown by the real MAVSDK over UDP loopback.

Stated error of the flown circle (true stub position, after the ω ramp, until the ramp down):
radial RMS ≤ 5 cm (max ≤ 10 cm), along-track RMS ≤ 8 cm (max ≤ 15 cm), height ≤ 5 cm, at
ω = 0.6 and 1.0 rad/s, R = 1 m. Measured on this machine: radial 0.5 / 1.5 cm RMS, along-track
1.9 / 2.3 cm RMS (a lag of the PX4-like cascade) at 0.6 / 1.0 rad/s.
"""

from __future__ import annotations

import asyncio
from dataclasses import replace

import numpy as np
import pytest

from aaal_flight.carrier.flight import FlightSignals, fly_carrier
from aaal_flight.carrier.plan import CarrierFlightConfig
from aaal_flight.carrier.trajectory import circle_errors
from aaal_flight.edges.vehicle_link import VehicleLinkConfig
from mocap.base.ports import free_udp_port
from mocap.scene.trajectory import CarrierConfig
from sim_stub.px4_modes import FlightMode
from sim_stub.vehicle_config import StubVehicleConfig, default_configs
from sim_stub.world import running_stub

MAV_CMD_COMPONENT_ARM_DISARM = 400
RAMP_S = 2.0
CIRCLE = CarrierConfig(kind="circle", center_enu_m=(0.0, 0.0, 1.5), radius_m=1.0,
                       omega_rad_s=0.6, ramp_s=RAMP_S)
# a short ramp down keeps each test near 15 s of wall time
FLIGHT = CarrierFlightConfig(stop_ramp_s=1.5)


def _carrier_configs(**overrides) -> list[StubVehicleConfig]:
    cfgs = default_configs(2)
    out = [StubVehicleConfig(**{**c.__dict__, "gcs_port": free_udp_port()}) for c in cfgs]
    out[1] = replace(out[1], **overrides)
    return out


def link_to(carrier) -> VehicleLinkConfig:
    """The link to the stub's carrier: its URL and the system id it answers as."""
    return VehicleLinkConfig(url=carrier.mavsdk_url, system_id=carrier.cfg.system_id)


async def _sample_truth(world, out: list, period_s: float = 0.02) -> None:
    """The carrier's true position, stamped with the stub's physics time (not the time this
    task happened to run: after a stall it would pair an old position with a new time)."""
    while True:
        pose = next(p for p in world.true_poses() if p.body == "carrier")
        if not out or pose.t_mono_s > out[-1][0]:
            out.append((pose.t_mono_s, pose.p_enu_m))
        await asyncio.sleep(period_s)


@pytest.mark.parametrize("omega, end_by", [(0.6, "land command"), (1.0, "duration"),
                                           (2.0, "duration")])
async def test_that_the_flown_circle_matches_the_commanded_one(omega, end_by):
    traj = replace(CIRCLE, omega_rad_s=omega)
    fly_s = 7.0  # trajectory time: 2 s ramp + 5 s at full ω
    async with running_stub(vehicles=2, gps=True) as world:
        carrier = world.vehicle("carrier")
        truth: list = []
        sampler = asyncio.create_task(_sample_truth(world, truth))
        signals = FlightSignals()
        signals.start.set()
        loop = asyncio.get_running_loop()

        def on_event(kind: str, text: str) -> None:
            if kind == "flying" and end_by == "land command":
                loop.call_later(fly_s, signals.land.set)

        sent: list[tuple[float, float]] = []  # (trajectory time, commanded speed)

        def on_state(state: dict) -> None:
            if state["phase"] in ("flying", "stopping"):
                sent.append((state["t_traj_s"], float(np.linalg.norm(state["v_sp_enu_m_s"]))))

        res = await fly_carrier(link_to(carrier), traj, FLIGHT,
                                duration_s=None if end_by == "land command" else fly_s,
                                signals=signals, on_event=on_event, on_state=on_state)
        sampler.cancel()
        assert res.outcome == "landed", res
        assert carrier.sim.landed and not carrier.sim.crashed
        # it flew the whole trajectory and its stop ramp (how much longer a loaded machine took
        # is timing, not a property)
        assert res.flown_s >= fly_s + FLIGHT.stop_ramp_s - 0.1

        t = np.array([x[0] for x in truth]) - res.t0_mono_s
        p = np.array([x[1] for x in truth])
        win = (t >= RAMP_S) & (t <= fly_s)
        assert win.sum() > 150  # ~5 s at 50 Hz
        radial, along = circle_errors(traj, t[win], p[win])
        # a stub starved of CPU drops simulated time: the carrier then really lags the
        # setpoints (on the wall clock) by what it dropped, and only the maxima may show it
        lag_m = omega * traj.radius_m * world.dropped_s
        assert np.sqrt(np.mean(radial ** 2)) <= 0.05 and np.max(np.abs(radial)) <= 0.10 + lag_m
        assert np.sqrt(np.mean(along ** 2)) <= 0.08 and np.max(np.abs(along)) <= 0.15 + lag_m
        assert np.max(np.abs(p[win, 2] - 1.5)) <= 0.05
        # the carrier really went round: the phase advanced by ω over the window
        ang = np.unwrap(np.arctan2(p[win, 1], p[win, 0]))
        assert ang[-1] - ang[0] == pytest.approx(omega * (t[win][-1] - t[win][0]),
                                                    rel=0.05, abs=omega * world.dropped_s)

        # the setpoints on the wire: p+v+a+yaw, and the speed ramps from rest, never steps
        sps = [r for r in carrier.recorder.position_targets if r.t_mono_s >= res.t0_mono_s]
        assert all(r.fields["type_mask"] == 2048 for r in sps)
        speeds = np.array([np.linalg.norm(r.fields["v_enu_m_s"]) for r in sps])
        assert speeds.max() == pytest.approx(omega * 1.0, rel=0.02)
        # never a step: between two setpoints the speed changes by at most the ramps' rate
        # times the trajectory time between them (a loaded machine stretches that time; a
        # step to ωR would be 0.6–2 m/s in one 20 ms period)
        t_sp, v_sp = np.array(sent).T
        assert v_sp[0] < 0.05
        rate = omega * traj.radius_m / min(RAMP_S, FLIGHT.stop_ramp_s)
        assert np.all(np.abs(np.diff(v_sp)) <= rate * np.diff(t_sp) + 0.01)


async def test_that_an_abort_stops_the_carrier_into_hold():
    async with running_stub(vehicles=2, gps=True) as world:
        carrier = world.vehicle("carrier")
        signals = FlightSignals()
        signals.start.set()
        loop = asyncio.get_running_loop()

        def on_event(kind: str, text: str) -> None:
            if kind == "flying":
                loop.call_later(1.0, signals.request_abort, "operator abort (test)")

        res = await fly_carrier(link_to(carrier), CIRCLE, FLIGHT,
                                duration_s=30.0, signals=signals, on_event=on_event)
        assert res.outcome == "aborted" and res.reason == "operator abort (test)"
        assert carrier.sim.mode is FlightMode.HOLD
        assert carrier.sim.armed and not carrier.sim.landed
        assert res.flown_s >= 0.9  # the abort came at 1 s, not before
        # nothing keeps streaming after the abort
        n = len(carrier.recorder.position_targets)
        await asyncio.sleep(0.3)
        assert len(carrier.recorder.position_targets) == n


async def test_that_a_trajectory_outside_the_fence_is_refused_without_connecting():
    async with running_stub(vehicles=2, gps=True) as world:
        carrier = world.vehicle("carrier")
        res = await fly_carrier(link_to(carrier),
                                replace(CIRCLE, radius_m=2.9), FLIGHT)
        assert res.outcome == "refused" and any("fence" in p for p in res.problems)
        assert not carrier.recorder.commands and not carrier.sim.armed


async def test_that_the_vehicle_tilt_limit_refuses_omega_before_arming():
    # ω = 2 rad/s at R = 1 m fits our 30° (ω_max 2.38) but not the vehicle's 20° (1.89)
    cfgs = _carrier_configs(param_overrides=(("MPC_TILTMAX_AIR", 20.0),))
    flight = replace(FLIGHT, limits=replace(FLIGHT.limits, speed_max_m_s=5.0))
    fast = replace(CIRCLE, omega_rad_s=2.0)
    async with running_stub(cfgs, gps=True) as world:
        carrier = world.vehicle("carrier")
        res = await fly_carrier(link_to(carrier), fast, flight)
        assert res.outcome == "refused", res
        assert any("ω_max" in p and "20°" in p for p in res.problems)
        assert not any(c.fields["command"] == MAV_CMD_COMPONENT_ARM_DISARM
                       for c in carrier.recorder.commands)
        assert not carrier.sim.armed and carrier.sim.landed


async def test_that_aaal_carrier_flies_a_figure_eight_and_lands(capsys):
    import json

    from aaal_flight.cli import main
    async with running_stub(vehicles=2, gps=True) as world:
        carrier = world.vehicle("carrier")
        # the command runs its own event loop: in a thread, beside the stub's loop
        code = await asyncio.to_thread(main, [
            "carrier", "--connect", carrier.mavsdk_url, "--trajectory", "figure-eight",
            "--radius-m", "0.8", "--omega-rad-s", "0.8", "--altitude-m", "1.2",
            "--ramp-s", "1", "--duration-s", "5", "--set", "stop_ramp_s=1", "--json"])
        out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert code == 0 and out["outcome"] == "landed", out
        assert out["tracking_rms_m"] < 0.1
        assert carrier.sim.landed and not carrier.sim.crashed
        # the setpoints drew the lemniscate x = r sin φ, y = (r/2) sin 2φ at 1.2 m
        p = np.array([r.fields["p_enu_m"] for r in carrier.recorder.position_targets])
        flying = p[np.abs(p[:, 2] - 1.2) < 1e-6]
        x, y = flying[:, 0], flying[:, 1]
        assert np.max(np.abs(y * y - x * x * (1.0 - x * x / 0.64))) < 1e-4  # y² = x²(1 − x²/r²)
        assert np.max(x) == pytest.approx(0.8, abs=0.01) and np.min(x) < -0.5  # past φ = π
