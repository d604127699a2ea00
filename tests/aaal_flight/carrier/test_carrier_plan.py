"""Carrier flight, pure parts: pre-flight trajectory checks, the ramp-up/ramp-down plan, errors."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from aaal_flight.carrier.plan import (
    G_M_S2,
    CarrierFlightConfig,
    CarrierLimits,
    validate_trajectory,
)
from aaal_flight.carrier.trajectory import (
    CarrierSchedule,
    circle_errors,
    curve_at,
    phase_at,
    transit,
)
from aaal_flight.cli import main
from mocap.scene.trajectory import Carrier, CarrierConfig, omega_max_rad_s

CIRCLE = CarrierConfig(kind="circle", center_enu_m=(0.0, 0.0, 1.5), radius_m=1.0,
                       omega_rad_s=0.6, ramp_s=2.0)
CFG = CarrierFlightConfig()


def test_that_the_thesis_circles_pass_the_checks():
    for w in (0.6, 1.0):
        assert validate_trajectory(replace(CIRCLE, omega_rad_s=w), CFG) == []


@pytest.mark.parametrize("radius", [0.0, -1.0])
def test_that_a_radius_not_above_zero_is_refused(radius):
    problems = validate_trajectory(replace(CIRCLE, radius_m=radius), CFG)
    assert len(problems) == 1 and "radius must be > 0" in problems[0]


def test_that_omega_max_is_the_tilt_limited_rate_of_the_circle():
    # ω²R = g·tan θ at ω_max
    w = omega_max_rad_s(1.5, 25.0, G_M_S2)
    assert w * w * 1.5 == pytest.approx(G_M_S2 * math.tan(math.radians(25.0)))
    lim = CarrierLimits(tilt_max_deg=25.0, speed_max_m_s=100.0)
    cfg = replace(CFG, limits=lim)
    below = replace(CIRCLE, radius_m=1.5, omega_rad_s=0.99 * w)
    above = replace(CIRCLE, radius_m=1.5, omega_rad_s=1.01 * w)
    assert validate_trajectory(below, cfg) == []
    problems = validate_trajectory(above, cfg)
    assert len(problems) == 1 and "ω_max" in problems[0] and f"{w:.3f}" in problems[0]


def test_that_a_figure_eight_too_fast_for_the_tilt_limit_is_refused():
    fig8 = replace(CIRCLE, kind="figure_eight", omega_rad_s=1.0)
    assert validate_trajectory(fig8, CFG) == []
    # its peak acceleration is ~2·r·ω² along y: at 2 rad/s, 8 m/s² needs ~39° > 30°
    problems = validate_trajectory(replace(fig8, omega_rad_s=2.0), CFG)
    assert any("tilt" in p for p in problems)


def test_that_a_speed_above_the_vehicle_limit_is_refused():
    cfg = replace(CFG, limits=CarrierLimits(speed_max_m_s=0.8))
    problems = validate_trajectory(replace(CIRCLE, omega_rad_s=1.0), cfg)
    assert any("speed" in p and "0.8 m/s" in p for p in problems)
    line = CarrierConfig(kind="line", center_enu_m=(-2.0, 0.0, 1.5), speed_m_s=1.0,
                         length_m=3.0)
    assert any("speed" in p for p in validate_trajectory(line, cfg))
    assert validate_trajectory(replace(line, speed_m_s=0.5), cfg) == []


def test_that_a_path_outside_the_fence_margin_is_refused():
    # default box ±3 m with a 0.3 m margin: R = 2.6 fits, R = 2.75 does not
    assert validate_trajectory(replace(CIRCLE, radius_m=2.6, omega_rad_s=0.3), CFG) == []
    problems = validate_trajectory(replace(CIRCLE, radius_m=2.75, omega_rad_s=0.3), CFG)
    assert len(problems) == 1 and "fence" in problems[0]
    # a line that runs out of the box only at its end
    line = CarrierConfig(kind="line", center_enu_m=(-2.0, 0.0, 1.5), speed_m_s=0.5,
                         length_m=5.0)
    problems = validate_trajectory(line, CFG)
    assert len(problems) == 1 and "fence" in problems[0]
    assert validate_trajectory(replace(line, length_m=4.0), CFG) == []


def test_that_a_path_whose_predicted_stop_leaves_the_fence_is_refused():
    # the camera dry run's circle (centre 1 m off the box's, R = 1 m): every point lies
    # 0.7 m inside the margin, but at 2 rad/s the stop point of the flight's own fence check
    # (0.3 s on, then braking at 2.5 m/s²) leaves it, and the flight aborted there, 2.5 s in
    off_centre = replace(CIRCLE, center_enu_m=(-1.0, 0.0, 1.0), omega_rad_s=2.0, ramp_s=3.0)
    problems = validate_trajectory(off_centre, CFG)
    assert len(problems) == 1 and "predicted stop" in problems[0], problems
    assert validate_trajectory(replace(off_centre, omega_rad_s=1.5), CFG) == []
    bigger = replace(CFG, fence=replace(CFG.fence, x_min_m=-4.0, x_max_m=4.0))
    assert validate_trajectory(off_centre, bigger) == []


def test_that_the_ramp_down_after_the_duration_is_checked_too():
    # the circle fits, but a line stopped by its brake after the duration runs further
    line = CarrierConfig(kind="line", center_enu_m=(-2.5, 0.0, 1.5), speed_m_s=2.0,
                         accel_m_s2=1.0, brake_m_s2=0.25, length_m=30.0)
    # at t = 4 s it is at x = -2.5 + 2 + 2·2 = 3.5: outside; at 2 s it is at -0.5 m, moving at
    # 2 m/s, and braking at 0.25 m/s² takes 8 m more
    assert any("fence" in p for p in validate_trajectory(line, CFG, duration_s=2.0))


def test_that_altitude_bounds_and_the_take_off_column_are_checked():
    assert any("altitude" in p
               for p in validate_trajectory(replace(CIRCLE, center_enu_m=(0, 0, 0.2)), CFG))
    vert = CarrierConfig(kind="vertical", center_enu_m=(0.0, 0.0, 3.3), amplitude_m=0.5,
                         omega_rad_s=1.0)
    assert any("altitude" in p for p in validate_trajectory(vert, CFG))
    problems = validate_trajectory(CIRCLE, CFG, takeoff_enu_m=(5.0, 0.0, 0.0))
    assert len(problems) == 1 and "take-off" in problems[0]


@pytest.mark.parametrize("kind", ["circle", "figure_eight", "vertical"])
def test_that_the_plan_starts_at_rest_and_never_steps_in_velocity(kind):
    traj = replace(CIRCLE, kind=kind, omega_rad_s=1.0, amplitude_m=0.3)
    sched = CarrierSchedule(traj, stop_ramp_s=1.5)
    dt = 0.005
    s0 = sched.sample(0.0)
    assert np.allclose(s0.v_enu_m_s, 0.0)
    assert np.allclose(s0.p_enu_m, Carrier(traj).sample(0).p_enu_m)
    vs, ps = [], []
    t = 0.0
    while not sched.stopped(t):
        if t >= 5.3:
            sched.stop(t)
        s = sched.sample(t)
        vs.append(s.v_enu_m_s)
        ps.append(s.p_enu_m)
        t += dt
    vs, ps = np.array(vs), np.array(ps)
    a_bound = 2.0 * 1.0 ** 2 * 1.0 + 1.0 / 1.5 * 2.0  # |c''|ω² + |c'|φ̈, generously
    assert np.max(np.linalg.norm(np.diff(vs, axis=0), axis=1)) <= a_bound * dt
    # ends at rest, still on the curve
    end = sched.sample(t + 1.0)
    assert np.allclose(end.v_enu_m_s, 0.0) and np.allclose(end.a_enu_m_s2, 0.0)
    assert np.linalg.norm(vs[-1]) < 0.02
    # position is the integral of velocity (p, v, a consistent through the stop)
    assert np.max(np.abs(ps[-1] - ps[0] - np.sum(vs[:-1], axis=0) * dt)) < 0.02


def test_that_the_ramp_down_stays_on_the_curve():
    traj = replace(CIRCLE, kind="figure_eight", omega_rad_s=0.8)
    sched = CarrierSchedule(traj, stop_ramp_s=2.0)
    sched.stop(4.0)
    phi0, w0, _ = phase_at(traj, 4.0)
    for tau in (0.5, 1.0, 1.9, 3.0):
        s = sched.sample(4.0 + tau)
        tt = min(tau, 2.0)
        phi = phi0 + w0 * tt - 0.5 * w0 * tt * tt / 2.0
        c, c1, _ = curve_at(traj, phi)
        assert np.allclose(s.p_enu_m, c)
        assert np.allclose(s.v_enu_m_s, c1 * w0 * max(0.0, 1.0 - tau / 2.0))


def test_that_curve_at_matches_the_generator():
    for kind in ("circle", "figure_eight", "vertical"):
        traj = replace(CIRCLE, kind=kind, omega_rad_s=0.7, ramp_s=3.0)
        for t in (0.5, 2.0, 7.0):
            phi, phid, phidd = phase_at(traj, t)
            c, c1, c2 = curve_at(traj, phi)
            s = Carrier(traj).sample(t)
            assert np.allclose(s.p_enu_m, c)
            assert np.allclose(s.v_enu_m_s, c1 * phid)
            assert np.allclose(s.a_enu_m_s2, c2 * phid ** 2 + c1 * phidd)


def test_that_a_line_brakes_to_rest_on_its_direction():
    line = CarrierConfig(kind="line", center_enu_m=(0.0, 0.0, 1.5), heading_rad=math.pi / 2,
                         speed_m_s=1.0, accel_m_s2=1.0, brake_m_s2=0.5, length_m=20.0)
    sched = CarrierSchedule(line, stop_ramp_s=0.0)
    sched.stop(3.0)  # cruising at 1 m/s at y = 2.5 m
    assert not sched.stopped(4.9) and sched.stopped(5.0)
    end = sched.sample(10.0)
    assert np.allclose(end.p_enu_m, [0.0, 2.5 + 1.0, 1.5])  # + v²/(2b) = 1 m
    assert np.allclose(sched.sample(4.0).v_enu_m_s, [0.0, 0.5, 0.0])


def test_that_transit_goes_rest_to_rest():
    p0, p1 = np.array([1.5, 0.0, 1.5]), np.array([1.0, 0.0, 1.5])
    p, v, _, done = transit(p0, p1, 0.5, 0.0)
    assert np.allclose(p, p0) and np.allclose(v, 0) and not done
    p, v, _, done = transit(p0, p1, 0.5, 0.5)  # half-way in time: half-way, at peak speed
    assert np.allclose(p, (p0 + p1) / 2) and np.linalg.norm(v) == pytest.approx(0.75)
    p, v, a, done = transit(p0, p1, 0.5, 1.0)
    assert np.allclose(p, p1) and np.allclose(v, 0) and np.allclose(a, 0) and done


def test_that_circle_errors_measure_radius_and_lag():
    t = np.linspace(3.0, 8.0, 50)
    phi = np.array([phase_at(CIRCLE, x)[0] for x in t]) - 0.1  # 0.1 rad behind
    r = 1.05
    p = np.column_stack([r * np.cos(phi), r * np.sin(phi), np.full_like(phi, 1.5)])
    radial, along = circle_errors(CIRCLE, t, p)
    assert np.allclose(radial, 0.05) and np.allclose(along, -0.1)


def test_that_aaal_carrier_refuses_a_bad_trajectory_before_connecting(capsys):
    # nothing listens on this URL: a refusal must come before any connection attempt
    code = main(["carrier", "--connect", "udpin://127.0.0.1:1", "--radius-m", "1",
                 "--omega-rad-s", "3.0"])
    err = capsys.readouterr().err
    assert code == 2 and "refused before take-off" in err and "ω_max" in err
    assert main(["carrier", "--radius-m", "0", "--json"]) == 2
    assert '"refused"' in capsys.readouterr().out
    assert main(["carrier", "--trajectory", "figure-eight", "--check-only"]) == 0


def test_that_aaal_carrier_has_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["carrier", "--help"])
    assert exc.value.code == 0 and "--omega-rad-s" in capsys.readouterr().out
