"""Camera-aware acquisition (aaal_flight/core/visibility.py, docs/control.md §9)."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aaal_flight.core.attitude_planner import VehicleModel, plan_attitude
from aaal_flight.core.config import CompensatorConfig, ControllerConfig, EstimatorConfig
from aaal_flight.core.types import FollowerState, TargetMeasurement
from aaal_flight.core.visibility import (
    AcquisitionConfig,
    in_view,
    orbit_centre,
    pad_pixel,
    view_scale,
    watch_reference,
    wide_axis_yaw,
)
from aaal_flight.estimation.motion_kf import MotionKF, MotionKFConfig, fit_harmonic
from aaal_flight.loop.build import make_controller
from mocap.base.frames import quat_to_rotmat
from mocap.base.tomlconf import ConfigError, build
from mocap.scene.pad import CameraModel
from tests.conftest import examples

CAM = CameraModel()
VM = VehicleModel(tilt_max_deg=50.0)
LEVEL = np.eye(3)
G = np.array([0.0, 0.0, 9.81])


def test_that_a_point_straight_below_a_level_body_is_at_the_principal_point():
    u, v = pad_pixel(np.array([0.0, 0.0, -1.0]), LEVEL, CAM)
    assert math.isclose(u, CAM.cx_px, abs_tol=1e-9) and math.isclose(v, CAM.cy_px, abs_tol=1e-9)


def test_that_a_point_ahead_of_the_nose_is_towards_the_image_top_and_leaves_it_at_the_fov():
    # image top towards the nose (mocap/scene/pad.py); yaw 0: nose = world +x
    h = 1.05  # 1 m below the camera, which is 5 cm below the body centre
    u, v = pad_pixel(np.array([0.2, 0.0, -h]), LEVEL, CAM)
    assert v < CAM.cy_px and math.isclose(u, CAM.cx_px, abs_tol=1e-9)
    # the half field of view along the image's vertical axis: atan(cy / fy)
    edge = math.tan(math.atan2(CAM.cy_px, CAM.fy_px)) * 1.0
    assert in_view(np.array([0.98 * edge, 0.0, -h]), LEVEL, CAM, 0.0)
    assert not in_view(np.array([1.02 * edge, 0.0, -h]), LEVEL, CAM, 0.0)
    assert not in_view(np.array([0.0, 0.0, 1.0]), LEVEL, CAM, 0.0)  # above: behind it


def _tilted(u_a):
    return quat_to_rotmat(plan_attitude(np.asarray(u_a, dtype=float), 0.0, VM)[0])


def test_that_accelerating_towards_a_pad_ahead_swings_it_out_and_the_scale_keeps_it_in():
    r = np.array([0.35, 0.0, -1.0])  # pad ahead, near the image top
    keep, push = np.array([0.0, 0.0, 9.81]), np.array([5.0, 0.0, 0.0])
    assert in_view(r, _tilted(keep), CAM, 20.0)
    assert not in_view(r, _tilted(keep + push), CAM, 20.0)  # the camera looks back
    s = view_scale(keep, push, r, 0.0, VM, CAM, 20.0)
    assert 0.0 < s < 1.0
    assert in_view(r, _tilted(keep + s * push), CAM, 20.0)
    assert not in_view(r, _tilted(keep + min(1.0, s + 0.01) * push), CAM, 20.0)


def test_that_the_scale_is_one_when_the_pad_stays_in_view_or_is_lost_even_level():
    keep = np.array([0.0, 0.0, 9.81])
    # accelerating away from the pad turns the camera towards it
    assert view_scale(keep, np.array([-3.0, 0.0, 0.0]), np.array([0.2, 0.0, -1.0]), 0.0, VM,
                      CAM, 20.0) == 1.0
    assert view_scale(keep, np.array([5.0, 0.0, 0.0]), np.array([3.0, 0.0, -1.0]), 0.0, VM,
                      CAM, 20.0) == 1.0


@given(st.floats(0.3, 4.0), st.floats(0.2, 3.0), st.floats(-math.pi, math.pi),
       st.floats(-5, 5), st.floats(-5, 5))
@settings(max_examples=examples(200))
def test_that_the_orbit_centre_of_a_harmonic_state_is_the_circle_centre(w, r, phase, cx, cy):
    c = np.array([cx, cy, 1.0])
    p = c + r * np.array([math.cos(phase), math.sin(phase), 0.0])
    a = -w * w * (p - c)
    assert np.allclose(orbit_centre(p, a, w), c, atol=1e-9)


def test_that_the_watch_reference_climbs_follows_slowly_and_its_derivative_is_consistent():
    cfg = AcquisitionConfig(enabled=True, h_watch_m=2.0, w_watch_max_m_s=2.0,
                            k_watch_per_s=1.0, v_watch_max_m_s=1.0)
    p_t, v_t = np.array([1.0, 0.0, 1.0]), np.array([0.0, 2.0, 0.0])
    p_f, v_f = np.array([0.7, 0.0, 2.0]), np.array([0.3, -0.2, 0.5])
    u_v, du = watch_reference(p_f, v_f, p_t, v_t, p_t, v_t, cfg, 1.5)
    assert u_v[2] > 0.0  # 1 m above, 2 m wanted: climb
    assert math.isclose(u_v[2], 1.5 * 1.0)  # k_z (h_watch − e_p3), unsaturated
    assert np.allclose(u_v[:2], [0.3, 0.0])  # towards the pad at k_w·ρ
    # far away: the planar speed saturates at V_w and the climb at W_w
    u_far, _ = watch_reference(np.array([-5.0, 0.0, 1.0]), v_f, p_t, v_t, p_t, v_t, cfg, 1.5)
    assert math.isclose(math.hypot(u_far[0], u_far[1]), 1.0) and math.isclose(u_far[2], 2.0)
    # du is d/dt u_v with everything moving at its velocity (finite difference)
    h = 1e-6
    u2, _ = watch_reference(p_f + h * v_f, v_f, p_t + h * v_t, v_t, p_t + h * v_t, v_t, cfg, 1.5)
    assert np.allclose((u2 - u_v) / h, du, atol=1e-4)


def _cfg(**acq) -> ControllerConfig:
    return ControllerConfig(compensator=CompensatorConfig(kind="shc"),
                            estimator=EstimatorConfig(kind="harmonic"),
                            acquisition=AcquisitionConfig(**acq))


def _run(cfg: ControllerConfig, n: int = 60):
    """Pad moving at 2 m/s along +x from 0.3 m ahead of a hovering follower 1 m above it."""
    ctl = make_controller(cfg)
    out = []
    p_f, v_f = np.array([0.0, 0.0, 2.0]), np.zeros(3)
    for k in range(n):
        t = 0.01 * k
        p_t = np.array([0.3 + 2.0 * t, 0.0, 1.0])
        if k % 3 == 0:
            ctl.measure(TargetMeasurement(t, p_t))
        cmd, rec = ctl.step(FollowerState(t, p_f, v_f, np.array([1.0, 0.0, 0.0, 0.0])))
        out.append((cmd, rec, p_t - p_f))
    return ctl, out


def test_that_the_default_is_off_and_changes_nothing():
    assert not ControllerConfig().acquisition.enabled
    _, a = _run(_cfg())
    _, b = _run(_cfg(enabled=False, h_watch_m=5.0, view_limit_in_sync=True))
    for (ca, _, _), (cb, _, _) in zip(a, b, strict=True):
        assert np.array_equal(ca.q_wxyz, cb.q_wxyz) and ca.thrust_norm == cb.thrust_norm


def test_that_the_watch_phase_keeps_the_pad_in_view_and_does_not_run_the_compensator():
    on = _cfg(enabled=True, watch_min_s=10.0, watch_max_s=10.0, view_lead_s=0.0,
              view_margin_px=30.0)
    ctl, out = _run(on)
    lost_without = 0
    for cmd, rec, _ in out[1:]:
        r = rec.target.p_enu_m - np.array([0.0, 0.0, 2.0])  # the pad where the estimate is
        if in_view(r, LEVEL, CAM, 30.0):
            # where the pad is seen level, the commanded attitude keeps it in view
            assert in_view(r, quat_to_rotmat(cmd.q_wxyz), CAM, 30.0 - 1e-6)
        assert np.array_equal(rec.a_d_hat, np.zeros(3))
        assert rec.q == 0
    assert all(np.array_equal(v, np.zeros_like(v)) for v in ctl.compensator.state().values()
               if isinstance(v, np.ndarray))
    # the same situation without the watch phase tilts the pad out of view
    _, plain = _run(_cfg())
    for cmd, _, r in plain[1:]:
        lost_without += in_view(r, LEVEL, CAM, 30.0) and not in_view(
            r, quat_to_rotmat(cmd.q_wxyz), CAM, 30.0)
    assert lost_without > 0


def test_that_the_watch_phase_ends_after_watch_max_s():
    ctl, out = _run(_cfg(enabled=True, watch_min_s=0.2, watch_max_s=0.3,
                         require_converged=True), n=60)
    # after the hand-over the synchronization law is back: u_v = v_t − γ_q(e_p)
    _, rec, _ = out[-1]
    assert np.allclose(rec.u_v, rec.target.v_enu_m_s - rec.gamma_q)
    assert not ctl._watching
    _, rec_w, _ = out[10]
    assert rec_w.u_v[0] < rec_w.target.v_enu_m_s[0] - 0.5  # watching: not matching v_t


def test_that_the_watch_phase_starts_when_the_controller_flies_not_at_the_first_frame():
    """In flight the camera sees the pad while PX4 still hovers in its own mode before OFFBOARD
    (the dry run: 5-10 s of frames before the first step). The watch phase is the controller's
    first manoeuvre: it must still run then (it used to time out on the first frame's clock, so
    the dry run never climbed and lost the pad at the ramp's end, issue 17 item 5)."""
    cfg = _cfg(enabled=True, watch_min_s=1.5, watch_max_s=4.0)
    ctl = make_controller(cfg)
    p_t = np.array([0.0, 0.0, 1.0])
    for k in range(300):  # 10 s of 30 Hz frames of the standing pad before the first step
        ctl.measure(TargetMeasurement(k / 30.0, p_t))
    p_f = np.array([0.0, 0.0, 2.0])
    t0 = 10.0
    _, rec = ctl.step(FollowerState(t0, p_f, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))
    assert ctl._watching and rec.q == 0
    assert rec.u_v[2] > 0.0  # climbing towards h_watch_m
    _, rec = ctl.step(FollowerState(t0 + 4.01, p_f, np.zeros(3),
                                    np.array([1.0, 0.0, 0.0, 0.0])))
    assert not ctl._watching  # and it ends watch_max_s after the first step


@pytest.mark.parametrize("vz", [0.0, 0.5, 1.0])
def test_that_the_view_limit_in_sync_also_holds_back_the_descent_that_tilts_the_pad_out(vz):
    """The hand-over from the watch phase: 1.5 m above h_sync, still climbing at ``vz``, the pad
    (circling at 1.5 rad/s) 0.3 m off. The descent to h_sync cut u_z (to g/3 in the dry run),
    so the same horizontal command needed 45° of tilt and the pad left the view even with the
    feedback scaled to 0 — the limit gave up; scaling the descent keeps it in view (the dry run
    lost the pad at every hand-over, issue 17 item 5)."""
    cfg = ControllerConfig(compensator=CompensatorConfig(kind="shc"),
                           estimator=EstimatorConfig(kind="harmonic"),
                           acquisition=AcquisitionConfig(enabled=True, watch_min_s=0.0,
                                                         watch_max_s=0.0,
                                                         view_limit_in_sync=True))
    ctl = make_controller(cfg)
    w = 1.5

    def pad(t: float) -> np.ndarray:
        return np.array([math.cos(w * t), math.sin(w * t), 1.0])

    for k in range(31):
        ctl.measure(TargetMeasurement(k / 30, pad(k / 30)))
    p_f = pad(1.0) + np.array([0.3, 0.0, 1.5])
    cmd, rec = ctl.step(FollowerState(1.0, p_f, np.array([0.0, 0.0, vz]),
                                      np.array([1.0, 0.0, 0.0, 0.0])))
    assert rec.q == 0
    r_body = quat_to_rotmat(cmd.q_wxyz)
    assert in_view(pad(1.0) - p_f, r_body, CAM, 0.0)
    assert math.degrees(math.acos(r_body[2, 2])) < 30.0


def test_that_the_fast_start_gives_a_usable_omega_from_a_third_of_a_second_of_frames():
    w, r = 2.2, 1.0
    err = {}
    for fast in (False, True):
        kf = MotionKF(dataclasses.replace(MotionKFConfig(model="harmonic"),
                                          omega_fast_start=fast))
        for k in range(11):  # 30 Hz, 0.33 s
            t = k / 30.0
            kf.update(TargetMeasurement(t, np.array([r * math.cos(w * t), r * math.sin(w * t),
                                                     1.0])))
        err[fast] = abs(kf.omega_rad_s - w)
    assert err[True] < 0.5 * err[False]
    assert not MotionKFConfig().omega_fast_start


# arcs of 8-15 frames at 30 Hz (what a standing-start camera sees before the pad leaves the
# view) at the rates where the acquisition matters; slower arcs bend less than the noise. A
# fixed population, not hypothesis: the ω error has a tail, longer for short arcs (3000 arcs:
# p95 4.9 %, worst 11 % from 12 frames on; p95 9 %, worst 37 % below), so the test bounds its
# distribution per arc length rather than every single arc.
def test_that_the_fit_finds_the_turn_rate_of_short_noisy_arcs():
    rng = np.random.default_rng(7)
    errs: dict[bool, list[float]] = {False: [], True: []}  # keyed by "12 frames or more"
    for _ in range(600):
        w, n, phase = rng.uniform(1.5, 3.5), int(rng.integers(8, 16)), rng.uniform(-3.1, 3.1)
        t = np.arange(n) / 30.0
        t = t - t[-1]
        xy = np.column_stack([np.cos(w * t + phase), np.sin(w * t + phase)])
        fit = fit_harmonic(t, xy + rng.normal(0.0, 0.002, xy.shape), 4.0)
        assert fit is not None
        w_hat, states = fit
        errs[n >= 12].append(abs(w_hat - w) / w)
        # the state at the newest sample: position and velocity of the circle there
        assert math.hypot(states[0][0] - math.cos(phase), states[1][0] - math.sin(phase)) < 0.04
        assert math.hypot(states[0][1] + w * math.sin(phase),
                          states[1][1] - w * math.cos(phase)) < 0.15 * w
    long_arcs, short_arcs = np.array(errs[True]), np.array(errs[False])
    assert np.median(long_arcs) <= 0.035 and np.percentile(long_arcs, 95) <= 0.07
    assert long_arcs.max() <= 0.2
    assert np.median(short_arcs) <= 0.035 and np.percentile(short_arcs, 95) <= 0.13
    assert short_arcs.max() <= 0.45


def test_that_a_straight_line_gives_no_turn_rate_and_a_standing_pad_no_fit():
    t = np.arange(10) / 30.0 - 0.3
    w, states = fit_harmonic(t, np.column_stack([2.0 * t, -t]), 4.0)
    assert w < 1e-6 and np.allclose([s[1] for s in states], [2.0, -1.0])
    assert fit_harmonic(t, np.zeros((10, 2)), 4.0) is None


def test_that_the_heading_turns_the_tilt_onto_the_wide_image_axis_at_a_bounded_rate():
    cfg = AcquisitionConfig(enabled=True, yaw_align=True, yaw_rate_max_rad_s=3.0)
    u = np.array([4.0, 0.0, 9.81])  # horizontal acceleration along +x
    yaw = 0.3
    for _ in range(200):
        new = wide_axis_yaw(yaw, u, 0.01, cfg)
        assert abs(math.remainder(new - yaw, 2 * math.pi)) <= 0.03 + 1e-12
        yaw = new
    # body y along ±x: the tilt is about the body x axis, which stays horizontal
    r = quat_to_rotmat(plan_attitude(u, yaw, VM)[0])
    assert abs(r[2, 0]) < 1e-6 and abs(abs(r[0, 1]) - math.cos(math.atan2(4.0, 9.81))) < 1e-6
    # a pad straight below is then further inside the image than with the tilt on the
    # narrow axis (yaw 0): the wide axis has the larger half field of view
    below = np.array([0.0, 0.0, -0.8])
    u_al, _ = pad_pixel(below, r, CAM)
    _, v_0 = pad_pixel(below, _tilted(u), CAM)
    assert abs(u_al - CAM.cx_px) / CAM.cx_px < abs(v_0 - CAM.cy_px) / CAM.cy_px
    # no heading change for a small horizontal acceleration
    assert wide_axis_yaw(0.3, np.array([0.5, 0.0, 9.81]), 0.01, cfg) == 0.3


def test_that_the_acquisition_table_loads_with_its_camera_and_bad_keys_are_refused():
    table = {"acquisition": {"enabled": True, "yaw_align": True, "h_watch_m": 3.0,
                             "camera": {"fx_px": 250.0, "fy_px": 250.0}}}
    cfg = build(ControllerConfig, table, source="x.toml", prefix="controller")
    assert cfg.acquisition.enabled and cfg.acquisition.h_watch_m == 3.0
    assert cfg.acquisition.camera.fx_px == 250.0 and cfg.acquisition.camera.width_px == 640
    with pytest.raises(ConfigError, match="h_watch"):
        build(ControllerConfig, {"acquisition": {"h_watch_m": -1.0}}, source="x.toml",
              prefix="controller")
    with pytest.raises(ConfigError, match="acquisition"):
        build(ControllerConfig, {"acquisition": {"no_such_key": 1}}, source="x.toml",
              prefix="controller")


def test_that_with_the_fast_start_a_replay_still_equals_the_in_order_run():
    from tests.aaal_flight.estimation.harmonic import circle_track
    tr = circle_track(2.0, 1.0, 30.0, 0.002, 1.5, np.random.default_rng(5))
    n = len(tr.t_s)
    cfg = MotionKFConfig(model="harmonic", omega_fast_start=True)
    in_order, late = MotionKF(cfg), MotionKF(cfg)
    for k in range(n):
        in_order.update(TargetMeasurement(float(tr.t_s[k]), tr.p_meas[k]))
    # blocks of 4 arriving in reverse, inside the fit's first second
    order = [*range(4), *(k for b in range(4, n, 4) for k in reversed(range(b, min(b + 4, n))))]
    for k in order:
        late.update(TargetMeasurement(float(tr.t_s[k]), tr.p_meas[k]))
    assert late.replays > 0
    a, b = in_order.estimate(1.5), late.estimate(1.5)
    for f in ("p_enu_m", "v_enu_m_s", "a_enu_m_s2"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0, atol=1e-9)
    assert abs(in_order.omega_rad_s - 2.0) < 0.2


def test_that_the_fit_uses_the_whole_first_second_across_a_gap():
    # what a standing start at 1.85 rad/s saw: 0-0.37 s, then 0.8-0.97 s (2 mm noise)
    w = 1.85
    t = np.array([k / 30.0 for k in range(12)] + [0.8 + k / 30.0 for k in range(6)])
    xy = np.column_stack([np.cos(w * t), np.sin(w * t)])
    xy += np.random.default_rng(3).normal(0.0, 0.002, xy.shape)
    w_hat, states = fit_harmonic(t - t[-1], xy, 4.0)
    assert abs(w_hat - w) < 0.03 * w
    assert math.hypot(states[0][0] - math.cos(w * t[-1]), states[1][0] - math.sin(w * t[-1])) \
        < 0.01



def test_that_with_the_rendered_camera_the_acquisition_lands_where_the_plain_catch_up_fails():
    # the benchmark's Table 2 world (rendered images, the app's detector), harmonic + AHC, at
    # rates where the plain standing-start catch-up loses the pad (docs/control.md §9)
    from pathlib import Path

    from aaal_flight.sim.runner import run_landing
    from aaal_flight.sim.scenario import load_scenario
    scn = Path(__file__).resolve().parents[3] / "scenarios" / "table2_camera.toml"
    base = ['controller.estimator.kind="harmonic"', 'controller.compensator.kind="ahc"']
    on = ["controller.acquisition.enabled=true", "controller.acquisition.yaw_align=true",
          "controller.estimator.harmonic.omega_fast_start=true",
          "controller.logic.max_meas_age_s=0.8"]
    landed = {False: 0, True: 0}
    for acq in (False, True):
        for w in (1.9, 2.1, 2.3):
            r = run_landing(load_scenario(scn, base + (on if acq else [])
                                          + [f"carrier.omega_rad_s={w}"]))
            landed[acq] += r.landed
    assert landed[True] >= 2 and landed[True] > landed[False]


def _point_at_pixel(u, v, depth_m, r_body_world):
    """The world point (from the body centre) that the pinhole puts at pixel (u, v), depth_m
    along the optical axis: the camera model inverted (mocap/scene/pad.py's extrinsics)."""
    r_cam = np.array([(u - CAM.cx_px) / CAM.fx_px * depth_m,
                      (v - CAM.cy_px) / CAM.fy_px * depth_m, depth_m])
    return r_body_world @ (CAM.r_body_cam @ r_cam + CAM.t_body_cam)


@pytest.mark.parametrize("u, v, depth", [(100.0, 400.0, 2.5), (600.0, 20.0, 0.7)])
def test_that_an_off_axis_point_lands_on_its_pinhole_pixel(u, v, depth):
    r = _point_at_pixel(u, v, depth, _tilted([2.0, -1.0, 9.81]))
    assert pad_pixel(r, _tilted([2.0, -1.0, 9.81]), CAM) == pytest.approx((u, v))


@pytest.mark.parametrize("u, v, seen", [
    (20.5, 240.0, True), (19.5, 240.0, False),  # the left margin (20 px)
    (619.0 - 0.5, 240.0, True), (619.0 + 0.5, 240.0, False),  # width − 1 − margin
    (320.0, 20.5, True), (320.0, 19.5, False),
    (320.0, 459.0 - 0.5, True), (320.0, 459.0 + 0.5, False),  # height − 1 − margin
])
def test_that_the_view_is_the_image_less_its_margin(u, v, seen):
    assert in_view(_point_at_pixel(u, v, 1.5, LEVEL), LEVEL, CAM, 20.0) is seen


def test_that_the_view_scale_keeps_the_vertical_whole_unless_told():
    r, keep, push = np.array([0.35, 0.0, -1.0]), G.copy(), np.array([5.0, 0.0, -4.0])
    s = view_scale(keep, push, r, 0.0, VM, CAM, 20.0)
    assert 0.0 < s < 1.0
    # the same as the horizontal part scaled on a feed-forward holding the vertical part
    assert s == view_scale(keep + [0.0, 0.0, -4.0], push * [1, 1, 0], r, 0.0, VM, CAM, 20.0)
    assert s != view_scale(keep, push, r, 0.0, VM, CAM, 20.0, scale_vertical=True)


def test_that_the_view_scale_is_one_when_the_whole_command_keeps_the_pad_in_view():
    r, keep, push = np.array([0.35, 0.0, -1.0]), G.copy(), np.array([0.5, 0.0, 0.0])
    assert in_view(r, _tilted(keep + push), CAM, 20.0)
    assert not in_view(r, _tilted(keep + 2.0 * push), CAM, 20.0)  # twice would lose it
    assert view_scale(keep, push, r, 0.0, VM, CAM, 20.0) == 1.0


@pytest.mark.parametrize("p_f, v_t", [
    ([0.7, 0.2, 2.0], [0.0, 2.0, 0.3]),  # both planar axes, unsaturated
    ([-5.0, 3.0, 1.2], [1.0, 2.0, -0.4]),  # planar saturation
    ([0.9, -0.1, 8.0], [0.5, 0.0, 0.6]),  # far above h_watch: the vertical saturates
])
def test_that_the_watch_derivative_is_the_references_rate_along_the_motion(p_f, v_t):
    cfg = AcquisitionConfig(enabled=True, h_watch_m=2.0, w_watch_max_m_s=2.0,
                            k_watch_per_s=1.0, v_watch_max_m_s=1.0)
    p_t, v_t = np.array([1.0, 0.0, 1.0]), np.array(v_t)
    p_f, v_f = np.array(p_f), np.array([0.3, -0.2, 0.5])
    u_v, du = watch_reference(p_f, v_f, p_t, v_t, p_t, v_t, cfg, 1.5)
    h = 1e-6
    u2, _ = watch_reference(p_f + h * v_f, v_f, p_t + h * v_t, v_t, p_t + h * v_t, v_t, cfg,
                            1.5)
    assert np.allclose((u2 - u_v) / h, du, atol=1e-4)
    assert np.hypot(u_v[0], u_v[1]) == pytest.approx(min(1.0, 1.0 * np.hypot(
        *(p_f[:2] - p_t[:2]))))


@pytest.mark.parametrize("yaw, u, expected", [
    (2.0, [4.0, 0.0], math.pi / 2),  # body y along −x is nearer than along +x: turned over
    (-math.pi / 2 - 1.3, [4.0, 0.0], -math.pi / 2),  # 1.3 rad from −π/2: not turned over
    (0.3, [0.0, 4.0], 0.0),  # along y: the body y axis is the heading 0's
    (-2.5, [-3.0, 3.0], -3 * math.pi / 4),
])
def test_that_the_heading_goes_to_the_nearer_wide_axis_heading(yaw, u, expected):
    cfg = AcquisitionConfig(enabled=True, yaw_align=True, yaw_rate_max_rad_s=10.0)
    new = wide_axis_yaw(yaw, np.array([u[0], u[1], 9.81]), 1.0, cfg)  # no rate limit at 1 s
    assert -math.pi <= new < math.pi
    assert math.remainder(new - expected, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_that_the_turned_heading_is_wrapped():
    cfg = AcquisitionConfig(enabled=True, yaw_align=True, yaw_rate_max_rad_s=3.0)
    # the nearer wide-axis heading is −2.9 rad (≡ 3.38): 0.3 rad on from 3.0 is past π
    new = wide_axis_yaw(3.0, np.array([0.96, -3.88, 9.81]), 0.1, cfg)
    assert -math.pi <= new < math.pi and new == pytest.approx(3.3 - 2 * math.pi)


def test_that_integer_valued_inputs_are_taken_as_the_same_floats():
    # a state or command that happens to be given in integers (a config, a test, a replay)
    c = orbit_centre(np.array([1, 2, 3]), np.array([0, -4, 5]), 2.0)
    assert c.tolist() == [1.0, 1.0, 3.0]
    r, push = np.array([0.35, 0.0, -1.0]), np.array([5.0, 0.0, -4.5])
    assert view_scale(np.array([0, 0, 10]), push, r, 0.0, VM, CAM, 20.0) == \
        view_scale(np.array([0.0, 0.0, 10.0]), push, r, 0.0, VM, CAM, 20.0)
