"""The controller as a whole: config loading, a closed-loop landing, the no-target fallback."""

import math

import numpy as np
import pytest

from aaal_flight.core.attitude_planner import G_M_S2, limit_acceleration, plan_attitude
from aaal_flight.core.config import CompensatorConfig, ControllerConfig, EstimatorConfig
from aaal_flight.core.position_layer import gamma_q
from aaal_flight.core.types import FollowerState, TargetMeasurement
from aaal_flight.core.velocity_layer import VelocityLayerConfig
from aaal_flight.core.visibility import AcquisitionConfig, orbit_centre, watch_reference
from aaal_flight.loop.build import make_controller
from mocap.base.frames import quat_to_rotmat, tilt_rad
from mocap.base.tomlconf import ConfigError, build
from sim_stub.carrier import Carrier, CarrierConfig
from sim_stub.quadrotor import Quadrotor, QuadrotorParams, QuadrotorState


def _fly(cfg: ControllerConfig, omega: float, t_end_s: float = 20.0):
    """Ideal sensing, the table vehicle, the carrier on a 1 m circle already at speed.

    Returns the landing time, the last record, the relative velocity at touchdown and the
    largest tilt (deg) of the *commands* and of the u_a the law wanted before the limiter
    (the plant caps its own tilt, so its attitude would say nothing about the limiter)."""
    ctl = make_controller(cfg)
    car = Carrier(CarrierConfig(kind="circle", radius_m=1.0, omega_rad_s=omega, ramp_s=0.0))
    prm = QuadrotorParams()
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([2.0, 0.0, 2.0])))
    t, tilts = 0.0, {"cmd": 0.0, "wanted": 0.0}
    for _ in range(int(t_end_s / 0.01)):
        s = car.sample(t)
        ctl.measure(TargetMeasurement(t, s.p_enu_m, s.v_enu_m_s))
        st = quad.state
        cmd, rec = ctl.step(FollowerState(t, st.p_enu_m, st.v_enu_m_s, st.q_wxyz))
        assert np.all(np.isfinite(cmd.q_wxyz)) and 0.0 <= cmd.thrust_norm <= 1.0
        w = rec.u_a_wanted
        tilts["cmd"] = max(tilts["cmd"], math.degrees(tilt_rad(cmd.q_wxyz)))
        tilts["wanted"] = max(tilts["wanted"], math.degrees(math.atan2(math.hypot(w[0], w[1]),
                                                                       max(w[2], 1e-9))))
        if cmd.landed:
            return t, rec, st.v_enu_m_s - s.v_enu_m_s, tilts
        for _ in range(5):
            quad.step(0.002, cmd.q_wxyz, cmd.thrust_norm)
        t += 0.01
    pytest.fail(f"no landing within {t_end_s} s: q={rec.q}, e_p={rec.e_p}")


def test_that_po_lands_on_a_circling_carrier_with_ideal_sensing():
    cfg = ControllerConfig(compensator=CompensatorConfig(kind="po"),
                           estimator=EstimatorConfig(kind="ideal"))
    t, rec, v_rel, tilts = _fly(cfg, omega=1.0)
    assert rec.q == 2
    assert math.hypot(rec.e_p[0], rec.e_p[1]) <= 0.15
    assert abs(v_rel[2]) <= 1.0
    # the limiter had work to do (the start is 1 m off at 1 m/s relative) and the commands
    # stayed inside its budget
    assert tilts["wanted"] > cfg.vehicle.tilt_max_deg + 1.0
    assert tilts["cmd"] <= cfg.vehicle.tilt_max_deg + 1e-6
    # the record is the law: u_v = v_t − γ_q(e_p), e_v = v_f − u_v
    assert np.allclose(rec.u_v, rec.target.v_enu_m_s - rec.gamma_q)


def test_that_no_target_gives_a_level_hover_command():
    cfg = ControllerConfig(compensator=CompensatorConfig(kind="po"),
                           estimator=EstimatorConfig(kind="ideal"))
    ctl = make_controller(cfg)
    cmd, rec = ctl.step(FollowerState(0.0, np.zeros(3), np.zeros(3), np.array([1.0, 0, 0, 0])))
    assert np.isclose(tilt_rad(cmd.q_wxyz), 0.0)
    assert np.isclose(cmd.thrust_norm, cfg.vehicle.hover_thrust_norm)
    assert not cmd.landed and np.all(np.isnan(rec.e_p))


def test_that_the_initial_heading_is_held():
    yaw = 0.7
    q0 = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    ctl = make_controller(ControllerConfig(compensator=CompensatorConfig(kind="po"),
                                      estimator=EstimatorConfig(kind="ideal")))
    ctl.measure(TargetMeasurement(0.0, np.array([3.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])))
    cmd, _ = ctl.step(FollowerState(0.0, np.zeros(3), np.zeros(3), q0))
    bx = quat_to_rotmat(cmd.q_wxyz)[:, 0]
    assert np.isclose(math.atan2(bx[1], bx[0]), yaw)


@pytest.mark.parametrize("table, key", [
    ({"compensator": {"kind": "lqr"}}, "controller.compensator.kind"),
    ({"logic": {"r_m_m": -1.0}}, "controller.logic.r_m_m"),
    ({"velocity": {"k_v_per_s": [1.0, 2.0]}}, "controller.velocity.k_v_per_s"),
    ({"rate_hz": 5.0}, "controller.rate_hz"),
    ({"vehicle": {"mass": 1.0}}, "controller.vehicle.mass"),
])
def test_that_a_bad_controller_table_names_its_key(table, key):
    with pytest.raises(ConfigError) as err:
        build(ControllerConfig, table, source="scenario.toml", prefix="controller")
    assert err.value.key == key and err.value.source == "scenario.toml"


def test_that_inconsistent_radii_are_refused_at_load():
    with pytest.raises(ConfigError, match="r_touch_m"):
        build(ControllerConfig, {"position": {"r_touch_m": 0.4}}, source="s.toml",
              prefix="controller")
    # "below": the funnel's radius at the pad equal to r_in is refused too (r_m 0.5, Δ 0.25)
    table = {"logic": {"r_m_m": 0.5, "delta_m": 0.25}, "position": {"r_touch_m": 0.375}}
    with pytest.raises(ConfigError, match=r"r_touch_m \(0\.375\) must be below logic r_in"):
        build(ControllerConfig, table, source="s.toml", prefix="controller")
    table["position"]["r_touch_m"] = 0.25
    table["logic"]["touchdown_radius_m"] = 0.3  # the funnel at h_a: 0.273 m
    assert build(ControllerConfig, table, source="s.toml", prefix="controller").logic.r_in_m \
        == 0.375


def test_that_a_funnel_wider_than_the_touchdown_radius_at_h_a_is_refused():
    # r_touch 0.125: the funnel at h_a = 0.15 m is 0.125 + (0.25 − 0.125)·0.15/0.8 = 0.148 m,
    # wider than the 0.12 m touchdown radius: a follower 0.13 m off would sink onto the pad
    # in q = 1, the touchdown never committed
    table = {"position": {"r_touch_m": 0.125}}
    with pytest.raises(ConfigError, match=r"funnel's radius at h_a \(0\.148 m.*"
                                          r"touchdown_radius_m \(0\.12\)"):
        build(ControllerConfig, table, source="s.toml", prefix="controller")
    table["logic"] = {"touchdown_radius_m": 0.15}
    assert build(ControllerConfig, table, source="s.toml",
                 prefix="controller").logic.touchdown_radius_m == 0.15


def test_that_a_stale_carrier_estimate_stops_the_descent_and_the_landing():
    """Pad out of view: the estimate is dead reckoning; no touchdown on a ghost pad."""
    cfg = ControllerConfig(compensator=CompensatorConfig(kind="po"),
                           estimator=EstimatorConfig(kind="ideal"))
    ctl = make_controller(cfg)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    ctl.measure(TargetMeasurement(0.0, np.zeros(3), np.zeros(3)))
    # right over the pad, just above h_a, approach mode: would land on the next step if fresh
    ctl.step(FollowerState(0.0, np.array([0.0, 0.0, 0.5]), np.zeros(3), q0))
    assert ctl.q == 1
    _, rec = ctl.step(FollowerState(1.0, np.array([0.0, 0.0, 0.1]), np.zeros(3), q0))
    assert rec.q == 1 and rec.meas_age_s == 1.0
    assert rec.gamma_q[2] == 0.0  # holds height instead of descending
    ctl.measure(TargetMeasurement(1.0, np.zeros(3), np.zeros(3)))
    _, rec = ctl.step(FollowerState(1.01, np.array([0.0, 0.0, 0.1]), np.zeros(3), q0))
    assert rec.q == 2


@pytest.mark.parametrize("kind", ["po", "shc", "ahc"])
def test_that_the_compensator_works_on_the_controllers_own_velocity_layer(kind):
    # one velocity layer, no copy of its gains to keep equal ("set both" is gone)
    cfg = build(ControllerConfig, {"velocity": {"k_v_per_s": [2.0, 2.0, 2.0]},
                                   "compensator": {"kind": kind}}, source="s.toml",
                prefix="controller")
    ctl = make_controller(cfg)
    assert ctl.compensator.velocity is ctl.velocity
    np.testing.assert_array_equal(ctl.velocity.k_v_per_s, [2.0, 2.0, 2.0])


def _ctl():
    return make_controller(ControllerConfig(compensator=CompensatorConfig(kind="po"),
                                       estimator=EstimatorConfig(kind="kf")))


def test_that_non_finite_or_future_measurements_are_refused():
    ctl = _ctl()
    assert not ctl.measure(TargetMeasurement(0.0, np.array([np.nan, 0.0, 0.0])))
    assert not ctl.measure(TargetMeasurement(30.0, np.zeros(3)), t_now_s=0.0)
    assert ctl.rejected_measurements == 2
    for k in range(20):  # and the good ones that follow are all taken
        assert ctl.measure(TargetMeasurement(0.05 * k, np.zeros(3)), t_now_s=0.05 * k)
    est = ctl.estimator.estimate(1.0)
    assert np.all(np.isfinite(est.p_enu_m)) and np.allclose(est.p_enu_m, 0.0, atol=1e-3)


def test_that_an_overridden_command_does_not_wind_up_the_compensator():
    """The supervisor holds (sends level hover) for 2 s: told so, PO does not integrate it."""
    q0 = np.array([1.0, 0.0, 0.0, 0.0])

    def run(tell: bool) -> float:
        ctl = _ctl()
        peak = 0.0
        for k in range(300):
            t = 0.01 * k
            ctl.measure(TargetMeasurement(t, np.array([t, 0.0, 0.0])), t_now_s=t)  # 1 m/s east
            _, rec = ctl.step(FollowerState(t, np.array([-1.0, 0.0, 1.0]), np.zeros(3), q0))
            if tell:
                ctl.applied(q0, 0.5, overridden=True)  # the supervisor's hold replaced it
            peak = max(peak, float(np.linalg.norm(rec.a_d_hat)))
        return peak

    assert run(tell=False) > 10.0  # wound up to its bound
    assert run(tell=True) < 0.1  # frozen: nothing integrated


def test_that_supervisor_shaping_reaches_the_compensator_as_excess():
    ctl = _ctl()
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    ctl.measure(TargetMeasurement(0.0, np.zeros(3)), t_now_s=0.0)
    ctl.step(FollowerState(0.0, np.array([-1.0, 0.0, 1.0]), np.zeros(3), q0))
    wanted = ctl._u_wanted.copy()
    ctl.applied(q0, 0.5)  # level at hover thrust: the horizontal part was cut
    assert np.allclose(ctl._excess_prev, np.array([0.0, 0.0, 9.81]) - wanted)


def test_that_a_long_override_resets_the_compensator():
    ctl = _ctl()
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(100):  # learn something (a carrier running away at 1 m/s)
        t = 0.01 * k
        ctl.measure(TargetMeasurement(t, np.array([t, 0.0, 0.0])), t_now_s=t)
        ctl.step(FollowerState(t, np.array([-1.0, 0.0, 1.0]), np.zeros(3), q0))
    assert np.linalg.norm(ctl.compensator.estimate(np.zeros(3))) > 1.0
    for k in range(100, 250):  # then a 1.5 s hold
        t = 0.01 * k
        ctl.step(FollowerState(t, np.array([-1.0, 0.0, 1.0]), np.zeros(3), q0))
        ctl.applied(q0, 0.5, overridden=True)
    assert np.linalg.norm(ctl.compensator.estimate(np.zeros(3))) == 0.0


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_that_without_a_target_the_hover_and_the_record_say_so(yaw):
    # before the first carrier measurement: level at hover thrust on the follower's heading,
    # and a record whose errors are unknown (NaN), not zero
    cfg = ControllerConfig(compensator=CompensatorConfig(kind="shc"),
                           estimator=EstimatorConfig(kind="ideal"))
    ctl = make_controller(cfg)
    q0 = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    g_e3 = np.array([0.0, 0.0, G_M_S2])
    cmd, rec = ctl.step(FollowerState(1.25, np.zeros(3), np.zeros(3), q0))
    q_hover, thrust_n, thrust_norm = plan_attitude(g_e3, yaw, cfg.vehicle)
    assert cmd.t_s == 1.25 and cmd.landed is False
    assert np.allclose(cmd.q_wxyz, q_hover) and np.isclose(cmd.q_wxyz @ q0, 1.0)
    assert cmd.thrust_norm == thrust_norm and cmd.thrust_n == thrust_n
    assert rec.t_s == 1.25 and rec.q == 0
    for v in (rec.e_p, rec.e_v, rec.u_v, rec.gamma_q, rec.target.p_enu_m,
              rec.target.v_enu_m_s):
        assert v.shape == (3,) and np.all(np.isnan(v))
    assert rec.u_a.tolist() == g_e3.tolist() and rec.u_a_wanted.tolist() == g_e3.tolist()
    assert rec.a_d_hat.tolist() == [0.0] * 3 and rec.target.a_enu_m_s2.tolist() == [0.0] * 3
    assert rec.target.t_s == 1.25
    state = ctl.compensator.state()
    assert rec.compensator.keys() == state.keys()
    assert all(np.array_equal(rec.compensator[k], state[k]) for k in state)


def _watching(aim: str, estimator: str, omega_min_rad_s: float = 0.3):
    """A follower held 2 m above a carrier circling at 1 rad/s on a 1 m circle, the controller
    in its watch phase (it never ends here) for 3 s of measurements at 100 Hz."""
    cfg = ControllerConfig(compensator=CompensatorConfig(kind="shc"),
                           estimator=EstimatorConfig(kind=estimator),
                           acquisition=AcquisitionConfig(enabled=True, aim=aim,
                                                         watch_min_s=100.0,
                                                         watch_max_s=100.0,
                                                         omega_min_rad_s=omega_min_rad_s))
    ctl = make_controller(cfg)
    car = Carrier(CarrierConfig(kind="circle", radius_m=1.0, omega_rad_s=1.0, ramp_s=0.0))
    p_f, v_f = np.array([0.5, 0.5, 3.0]), np.array([0.2, -0.1, 0.0])
    for k in range(300):
        s = car.sample(0.01 * k)
        ctl.measure(TargetMeasurement(0.01 * k, s.p_enu_m, s.v_enu_m_s))
        cmd, rec = ctl.step(FollowerState(0.01 * k, p_f, v_f, np.array([1.0, 0, 0, 0])))
    # the watch step's command and record: as the synchronization's, for the watch law
    t = 0.01 * 299
    assert cmd.t_s == t and rec.t_s == t and cmd.landed is False and rec.q == 0
    # e_p is eq. (4) on the follower's position predicted across its state's lag
    assert np.allclose(rec.e_p, p_f + cfg.state_lag_s * v_f - rec.target.p_enu_m)
    assert np.allclose(rec.e_v, v_f - rec.u_v)
    assert np.allclose(rec.gamma_q, rec.target.v_enu_m_s - rec.u_v)
    assert rec.meas_age_s == pytest.approx(0.0) and rec.a_d_hat.tolist() == [0.0] * 3
    q_wxyz, thrust_n, thrust_norm = plan_attitude(rec.u_a, ctl._yaw, ctl.cfg.vehicle)
    assert np.allclose(cmd.q_wxyz, q_wxyz) and cmd.thrust_norm == pytest.approx(thrust_norm)
    assert cmd.thrust_n == pytest.approx(thrust_n)
    state = ctl.compensator.state()
    assert all(np.array_equal(rec.compensator[k], state[k]) for k in state)
    return ctl, rec, p_f, v_f


def test_that_the_watch_phase_aims_at_the_orbit_centre_once_the_turn_rate_is_known():
    ctl, rec, p_f, v_f = _watching("orbit_centre", "harmonic")
    w = ctl.estimator.omega_rad_s
    assert w == pytest.approx(1.0, abs=0.1)
    tg, acq = rec.target, ctl.cfg.acquisition
    centre = orbit_centre(tg.p_enu_m, tg.a_enu_m_s2, w)
    assert np.hypot(centre[0], centre[1]) < 0.2  # the carrier's circle is about the origin
    u_v, du = watch_reference(p_f, v_f, tg.p_enu_m, tg.v_enu_m_s, centre, np.zeros(3), acq,
                              ctl.cfg.position.k_z_per_s)
    assert np.allclose(rec.u_v, u_v)
    # the aim point stands still: its velocity enters du (u_a = g e3 + du − γ_v(e_v))
    assert np.allclose(rec.u_a_wanted - [0.0, 0.0, G_M_S2] + ctl.gamma_v(rec.e_v), du)


@pytest.mark.parametrize("aim, estimator, omega_min", [
    ("pad", "harmonic", 0.3),  # aimed at the pad by config
    ("orbit_centre", "harmonic", 5.0),  # a turn rate below omega_min: no centre to aim at
    ("orbit_centre", "ideal", 0.3),  # an estimator with no turn rate
])
def test_that_the_watch_phase_aims_at_the_pad_otherwise(aim, estimator, omega_min):
    ctl, rec, p_f, v_f = _watching(aim, estimator, omega_min)
    tg = rec.target
    u_v, du = watch_reference(p_f, v_f, tg.p_enu_m, tg.v_enu_m_s, tg.p_enu_m, tg.v_enu_m_s,
                              ctl.cfg.acquisition, ctl.cfg.position.k_z_per_s)
    assert np.allclose(rec.u_v, u_v)
    assert np.allclose(rec.u_a_wanted - [0.0, 0.0, G_M_S2] + ctl.gamma_v(rec.e_v), du)


def _law_step(ctl, t, p_f, v_f, q_f=(1.0, 0.0, 0.0, 0.0), **kw):
    """One controller step and eq. (18) recomputed from its public parts (the controllers here
    fly without the phase lead, test_lead.py's)."""
    cmd, rec = ctl.step(FollowerState(t, np.asarray(p_f, float), np.asarray(v_f, float),
                                      np.asarray(q_f, float)), **kw)
    cfg, tg = ctl.cfg, rec.target
    # eq. (4), the follower's position predicted across its state's lag (state_lag_s)
    e_p = np.asarray(p_f, float) + cfg.state_lag_s * np.asarray(v_f, float) - tg.p_enu_m
    gam, d_gam = gamma_q(rec.q, e_p, cfg.position, cfg.logic.r_in_m, cfg.logic.h_a_m)
    fresh = rec.meas_age_s <= cfg.logic.max_meas_age_s
    if rec.q == 1 and (not fresh or ctl.touchdown_deferred):
        gam[2], d_gam[2, :] = 0.0, 0.0  # dead reckoning or a deferred touchdown: no descent
    u_v = tg.v_enu_m_s - gam
    e_v = np.asarray(v_f, float) - u_v
    u_ff = np.array([0.0, 0.0, G_M_S2]) - rec.a_d_hat
    if cfg.estimator.feeds_forward_accel:
        u_ff = u_ff + tg.a_enu_m_s2
    u_fb = -(d_gam @ (e_v - gam)) - ctl.gamma_v(e_v)
    assert np.allclose(rec.e_p, e_p) and np.allclose(rec.gamma_q, gam)
    assert np.allclose(rec.u_v, u_v) and np.allclose(rec.e_v, e_v)
    assert np.allclose(rec.u_a_wanted, u_ff + u_fb)
    assert np.allclose(rec.u_a, limit_acceleration(u_ff, u_fb, cfg.vehicle))
    q_wxyz, thrust_n, thrust_norm = plan_attitude(rec.u_a, ctl._yaw, cfg.vehicle)
    assert np.allclose(cmd.q_wxyz, q_wxyz) and cmd.thrust_norm == pytest.approx(thrust_norm)
    assert cmd.thrust_n == pytest.approx(thrust_n) and cmd.t_s == t and rec.t_s == t
    assert rec.a_d_hat.dtype == float
    state = ctl.compensator.state()
    assert all(np.array_equal(rec.compensator[k], state[k]) for k in state)
    return cmd, rec


def test_that_a_step_is_eq_18_with_the_compensation_and_the_carrier_feed_forward():
    # SHC with K_ω > 0 (its estimate reads e_v), a harmonic estimator (it feeds â_t forward)
    cfg = build(ControllerConfig, {"compensator": {"kind": "shc", "shc": {"k_omega_per_s": 2.0}},
                                   "estimator": {"kind": "harmonic"},
                                   "velocity": {"lead_s": 0.0}}, source="t.toml",
                prefix="controller")
    assert cfg.estimator.feeds_forward_accel
    ctl = make_controller(cfg)
    car = Carrier(CarrierConfig(kind="circle", radius_m=1.0, omega_rad_s=1.0, ramp_s=0.0))
    for k in range(200):  # 2 s: the compensator and the estimate have something in them
        t = 0.01 * k
        s = car.sample(t)
        ctl.measure(TargetMeasurement(t, s.p_enu_m, s.v_enu_m_s), t_now_s=t)
        ctl.step(FollowerState(t, np.array([2.0, 0.0, 2.0]), np.array([0.0, 0.5, 0.0]),
                               np.array([1.0, 0.0, 0.0, 0.0])))
    _, rec = _law_step(ctl, 1.99, [2.0, 0.0, 2.0], [0.0, 0.5, 0.0])
    assert np.linalg.norm(rec.a_d_hat) > 0.1 and np.linalg.norm(rec.target.a_enu_m_s2) > 0.5
    assert rec.meas_age_s == pytest.approx(0.0)


def _over_the_pad(**kw):
    ctl = make_controller(ControllerConfig(compensator=CompensatorConfig(kind="shc"),
                                           estimator=EstimatorConfig(kind="ideal"),
                                           velocity=VelocityLayerConfig(lead_s=0.0), **kw))
    ctl.measure(TargetMeasurement(0.0, np.zeros(3), np.zeros(3)))
    return ctl


def test_that_a_stale_estimate_tracks_in_the_plane_but_stops_descending():
    ctl = _over_the_pad()
    _law_step(ctl, 0.0, [0.05, 0.0, 0.5], [0.0, 0.0, -0.2])  # over the pad: q = 1
    assert ctl.q == 1
    _, rec = _law_step(ctl, 0.0, [0.05, 0.0, 0.5], [0.0, 0.0, -0.2])
    assert rec.gamma_q[2] != 0.0  # fresh: descending
    _, rec = _law_step(ctl, 0.5, [0.05, 0.0, 0.5], [0.3, 0.0, -0.2])  # 0.5 s without one
    assert rec.q == 1 and rec.gamma_q[2] == 0.0 and rec.meas_age_s == 0.5


def test_that_a_touchdown_not_allowed_keeps_the_approach_and_stops_descending():
    ctl = _over_the_pad()
    _law_step(ctl, 0.0, [0.05, 0.0, 0.5], [0.0, 0.0, -0.2])
    cmd, rec = _law_step(ctl, 0.0, [0.05, 0.0, 0.1], [0.0, 0.0, -0.2],
                         touchdown_allowed=False)  # in the landing set
    assert rec.q == 1 and ctl.touchdown_deferred and not cmd.landed
    assert rec.gamma_q[2] == 0.0
    cmd, rec = _law_step(ctl, 0.0, [0.05, 0.0, 0.1], [0.0, 0.0, -0.2])
    assert rec.q == 2 and not ctl.touchdown_deferred and cmd.landed


def test_that_an_approach_not_allowed_keeps_synchronizing():
    ctl = _over_the_pad()
    _, rec = _law_step(ctl, 0.0, [0.05, 0.0, 1.0], [0.0, 0.0, 0.0], approach_allowed=False)
    assert rec.q == 0 and ctl.touchdown_deferred is False
    _, rec = _law_step(ctl, 0.0, [0.05, 0.0, 1.0], [0.0, 0.0, 0.0])
    assert rec.q == 1


def test_that_a_fixed_yaw_is_flown_whatever_the_followers_heading():
    ctl = _over_the_pad(yaw_mode="fixed", yaw_enu_rad=0.5)
    q_f = (math.cos(0.6), 0.0, 0.0, math.sin(0.6))  # heading 1.2 rad
    cmd, _ = _law_step(ctl, 0.0, [1.0, 0.0, 1.0], [0.0, 0.0, 0.0], q_f)
    bx = quat_to_rotmat(cmd.q_wxyz)[:, 0]
    assert math.atan2(bx[1], bx[0]) == pytest.approx(0.5, abs=1e-6)


def test_that_the_applied_attitude_and_thrust_give_the_excess_through_the_hover_model():
    ctl = _over_the_pad()
    ctl.step(FollowerState(0.0, np.array([1.0, 0.0, 1.0]), np.zeros(3),
                           np.array([1.0, 0.0, 0.0, 0.0])))
    wanted = ctl._u_wanted.copy()
    q = np.array([0.95, 0.1, -0.2, 0.2])
    q /= np.linalg.norm(q)
    ctl.applied(q, 0.4)
    a = 0.4 / ctl.cfg.vehicle.hover_thrust_norm * G_M_S2
    assert np.allclose(ctl._excess_prev, a * quat_to_rotmat(q)[:, 2] - wanted)
    before = ctl._excess_prev.copy()
    ctl.applied(q, math.nan)  # a thrust nobody knows is no excess
    assert np.array_equal(ctl._excess_prev, before)


def test_that_a_short_override_keeps_the_compensator_and_each_long_one_resets_it():
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    ctl = _ctl()

    def learn(k0):
        for k in range(k0, k0 + 100):  # a carrier running away at 1 m/s
            t = 0.01 * k
            ctl.measure(TargetMeasurement(t, np.array([t, 0.0, 0.0])), t_now_s=t)
            ctl.step(FollowerState(t, np.array([-1.0, 0.0, 1.0]), np.zeros(3), q0))
            ctl.applied(q0, 0.5)
        return k0 + 100

    def hold(k0, n):
        for k in range(k0, k0 + n):
            ctl.step(FollowerState(0.01 * k, np.array([-1.0, 0.0, 1.0]), np.zeros(3), q0))
            ctl.applied(q0, 0.5, overridden=True)
        return k0 + n

    k = hold(learn(0), 50)  # 0.5 s: shorter than override_reset_s (1 s)
    assert np.linalg.norm(ctl.compensator.estimate(np.zeros(3))) > 1.0
    k = hold(learn(k), 150)  # released in between: the clock starts again, then 1.5 s
    assert np.linalg.norm(ctl.compensator.estimate(np.zeros(3))) == 0.0
    k = hold(learn(k), 150)  # and a second long hold resets again
    assert np.linalg.norm(ctl.compensator.estimate(np.zeros(3))) == 0.0


def test_that_every_refused_measurement_is_counted():
    ctl = _ctl()
    for k in range(3):
        assert not ctl.measure(TargetMeasurement(float(k), np.array([math.nan, 0.0, 0.0])))
    assert ctl.rejected_measurements == 3


def test_that_the_follower_position_is_predicted_across_its_state_lag():
    # follower and pad together at 2 m/s; the follower's state (EKF2 + telemetry) is its truth
    # of 15 ms ago, 3 cm behind: predicted across the lag, the error is the true one, zero in
    # the plane; taken as it came, the planar loop would centre the lagged position and the
    # true one would ride 3 cm ahead of the pad
    ctl = _over_the_pad()
    assert ctl.cfg.state_lag_s == 0.015
    ctl.measure(TargetMeasurement(1.0, np.array([2.0, 0.0, 0.0]), np.array([2.0, 0.0, 0.0])))
    _, rec = ctl.step(FollowerState(1.0, np.array([1.97, 0.0, 0.5]), np.array([2.0, 0.0, 0.0]),
                                    np.array([1.0, 0.0, 0.0, 0.0])))
    assert rec.e_p == pytest.approx([0.0, 0.0, 0.5], abs=1e-12)
