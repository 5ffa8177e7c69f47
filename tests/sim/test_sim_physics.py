"""Vehicle, estimator and autopilot properties, run in lockstep without sockets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from salvo.missionitem import MissionItem, mavlink
from sim import simvehicle
from sim.autopilot import Mode
from sim.estimator import Q_HEADING, Q_POS, Q_WIND, NavEstimator
from sim.vehicle import GpsFix, Unicycle, WindSpec
from sim_helpers import fit_circle, home_item, quiet_world, speed_item, waypoint

DT = 0.02
Y0 = 60 * 0.3048  # start north [m]


def test_turn_radius_is_v_over_max_rate(scenario):
    lim = scenario.limits
    body = Unicycle(lim, x=0.0, y=0.0, heading=0.0, speed=lim.v_max_m_s, altitude=30.0)
    xs, ys = [], []
    for k in range(3000):
        body.step(DT, lim.gamma_max_rad_s2, 0.0, (0.0, 0.0))
        if k > 1000:
            xs.append(body.state[0])
            ys.append(body.state[1])
    assert body.state[3] == lim.heading_rate_max_rad_s
    _, _, r = fit_circle(np.array(xs), np.array(ys))
    assert abs(r - lim.min_turn_radius_m) < 1e-3 * lim.min_turn_radius_m


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-10, 10), st.floats(-50, 50)), min_size=5, max_size=40))
def test_rate_speed_and_control_limits_hold(scenario, controls):
    lim = scenario.limits
    body = Unicycle(lim, x=0.0, y=0.0, heading=1.0, speed=6.0, altitude=30.0)
    for gamma, accel in controls:
        _, _, _, om0, v0, _ = body.state
        for _ in range(25):
            body.step(DT, gamma, accel, (0.0, 0.0))
        _, _, _, om1, v1, _ = body.state
        assert abs(om1) <= lim.heading_rate_max_rad_s + 1e-12
        assert lim.v_min_m_s - 1e-12 <= v1 <= lim.v_max_m_s + 1e-12
        assert abs(om1 - om0) <= 25 * DT * lim.gamma_max_rad_s2 + 1e-9
        assert abs(v1 - v0) <= 25 * DT * lim.accel_max_m_s2 + 1e-9


def test_loiter_radius_matches_parameter(scenario):
    world = quiet_world(scenario)
    ap = world.vehicles[0].autopilot
    world.run_for(60.0)
    log = world.truth_log(0)
    late = log.t_s > 30.0
    cx, cy, r = fit_circle(log.x_m[late], log.y_m[late])
    assert ap.mode == Mode.LOITER
    assert abs(r - ap.params["WP_LOITER_RAD"]) < 0.3
    d = np.hypot(log.x_m[late] - cx, log.y_m[late] - cy)
    assert np.ptp(d) < 0.6


def test_estimator_error_bounded_under_noise_and_wind(scenario):
    wind = WindSpec(2.0, -1.0, gust_sigma_m_s=0.5, gust_tau_s=3.0)
    world = quiet_world(scenario, gps_noise_m=1.0, gps_latency_s=0.15,
                        heading_noise_rad=0.02, wind=wind)
    v = world.vehicles[0]
    errs, herrs = [], []
    for _ in range(60):
        world.run_for(1.0)
        nav = v.estimator.nav()
        x, y, th, *_ = v.body.state
        errs.append(math.hypot(nav.x - x, nav.y - y))
        herrs.append(abs(math.remainder(nav.heading - th, 2 * math.pi)))
    assert v.estimator.converged
    late = np.array(errs[10:])
    assert np.sqrt(np.mean(late ** 2)) < 1.5
    assert max(herrs[10:]) < math.radians(5)


def _fly_mission(scenario, items, seconds, **kw):
    world = quiet_world(scenario, hold=True, **kw)
    v = world.vehicles[0]
    ap = v.autopilot
    ap.commit_mission(0, tuple(items))
    world.run_for(3.0)
    assert ap.arm(True, force=False)[0] == mavlink.MAV_RESULT_ACCEPTED
    assert ap.set_mode(int(Mode.AUTO))[0] == mavlink.MAV_RESULT_ACCEPTED
    assert ap.held  # AUTO alone does not release a held vehicle
    assert ap.mission_start(0, 0)[0] == mavlink.MAV_RESULT_ACCEPTED
    world.run_for(seconds)
    return world, v


def test_ground_speed_legs_and_acceptance_radius(scenario):
    sc = scenario
    items = [home_item(), speed_item(1, 6.0), waypoint(sc, 2, 160, Y0, radius=3.0),
             speed_item(3, 8.5), waypoint(sc, 4, 160, 200, radius=3.0),
             MissionItem(5, 2, mavlink.MAV_CMD_NAV_DELAY, param1=-1, param2=-1, param3=-1,
                         param4=0.0)]
    # released by MISSION_START at t = 3 s
    world = quiet_world(sc, hold=True)
    v = world.vehicles[0]
    ap = v.autopilot
    ap.commit_mission(0, tuple(items[:5]))
    world.run_for(3.0)
    ap.arm(True, force=False)
    assert ap.mission_start(0, 0)[0] == mavlink.MAV_RESULT_ACCEPTED
    world.run_for(60.0)
    log = world.truth_log(0)
    leg1 = (log.x_m > 40) & (log.x_m < 150) & (log.t_s > 5)
    assert abs(np.median(log.ground_speed_m_s[leg1]) - 6.0) < 0.03
    assert np.max(np.abs(log.y_m[leg1] - Y0)) < 0.3
    t4 = log.t_s[np.argmax(np.hypot(log.x_m - 160, log.y_m - 200) < 3.0)]
    leg2 = (log.y_m > 120) & (log.y_m < 190) & (log.t_s < t4)
    assert abs(np.median(log.ground_speed_m_s[leg2]) - 8.5) < 0.03
    assert np.max(np.abs(log.x_m[leg2] - 160)) < 0.5
    # waypoint 2 accepted on its 3 m circle, not earlier
    d = np.hypot(log.x_m - 160, log.y_m - Y0)
    assert d.min() < 3.0
    reached = [e for e in ap.events if e[0] == "reached"]
    assert [e[1] for e in reached] == [1, 2, 3, 4]


def test_ground_speed_held_in_wind(scenario):
    sc = scenario
    items = [home_item(), speed_item(1, 7.0), waypoint(sc, 2, 300, Y0, radius=3.0)]
    world, v = _fly_mission(sc, items, 30.0, wind=WindSpec(2.5, 1.5), gps_noise_m=0.3)
    log = world.truth_log(0)
    leg = (log.x_m > 120) & (log.x_m < 280)
    assert abs(np.median(log.ground_speed_m_s[leg]) - 7.0) < 0.1
    assert np.max(np.abs(log.y_m[leg] - Y0)) < 1.5


def test_loiter_turns_count_radius_and_direction(scenario):
    sc = scenario
    items = [home_item(), waypoint(sc, 1, 100, 18),
             waypoint(sc, 2, 150, 80, command=mavlink.MAV_CMD_NAV_LOITER_TURNS, p1=2, p3=-25.0),
             waypoint(sc, 3, 300, 80)]
    world, v = _fly_mission(sc, items, 90.0)
    ap = v.autopilot
    log = world.truth_log(0)
    reached = {e[1] for e in ap.events if e[0] == "reached"}
    assert {1, 2} <= reached
    on = (np.hypot(log.x_m - 150, log.y_m - 80) < 30) & (log.t_s > 25)
    cx, cy, r = fit_circle(log.x_m[on], log.y_m[on])
    assert abs(r - 25.0) < 1.0
    # counter-clockwise: heading rate positive while circling
    assert np.median(log.heading_rate_rad_s[on]) > 0


def test_hold_release_exact_and_deterministic(scenario):
    def run(seed, armed_after_s):
        world = quiet_world(scenario, seed=seed, hold=True, gps_noise_m=0.7,
                            heading_noise_rad=0.02, gps_latency_s=0.1,
                            wind=WindSpec(1.0, 0.5, gust_sigma_m_s=0.8))
        v = world.vehicles[0]
        ap = v.autopilot
        release = 7.013  # not on the 20 ms grid
        hh, rem = divmod(world.epoch_utc_s + release, 3600.0)
        mm, ss = divmod(rem, 60.0)
        items = [home_item(),
                 MissionItem(1, 2, mavlink.MAV_CMD_NAV_DELAY, param1=-1, param2=-1,
                             param3=float(mm), param4=float(ss)),
                 speed_item(2, 8.0), waypoint(scenario, 3, 200, 60)]
        ap.commit_mission(0, tuple(items))
        world.run_for(armed_after_s)  # how long it was held must not matter
        ap.arm(True, force=False)
        ap.set_mode(int(Mode.AUTO))
        world.run_for(30.0)
        return world, release

    (w1, rel), (w2, _), (w3, _) = run(5, 2.0), run(5, 3.37), run(6, 2.0)
    a, b, c = w1.truth_log(0), w2.truth_log(0), w3.truth_log(0)
    start = w1.vehicles[0].start
    before = a.t_s <= rel + 1e-5
    assert np.all(a.x_m[before] == start[0]) and np.all(a.y_m[before] == start[1])
    assert np.any(np.abs(a.t_s - rel) < 1e-5)  # a truth sample at the release instant
    assert a.x_m[a.t_s > rel + 1e-5][0] > start[0]
    after_a, after_b = a.t_s > rel + 1e-5, b.t_s > rel + 1e-5
    n = min(after_a.sum(), after_b.sum())
    assert n > 1000
    assert np.array_equal(a.x_m[after_a][:n], b.x_m[after_b][:n])
    assert np.array_equal(a.heading_rad[after_a][:n], b.heading_rad[after_b][:n])
    assert not np.array_equal(a.x_m[after_a], c.x_m[c.t_s > rel + 1e-5])


def test_fix_fusion_is_the_textbook_ekf_update():
    """One fix through the error-state filterpy filter equals the EKF predict and update
    written out (F, Q, H, h(x), wrapped heading residual, Joseph-form covariance)."""
    L, va, T = 0.1, 12.0, 0.2
    est = NavEstimator(gps_noise_m=0.5, gps_vel_noise_m_s=0.1, heading_noise_rad=0.01,
                       latency_s=L)
    est.reset(x=10.0, y=-5.0, heading=3.1, pos_sigma_m=2.0, heading_sigma_rad=0.1,
              wind_sigma_m_s=2.0, converged=False)
    for _ in range(10):
        est.propagate(T / 10, 0.05, va)
    m, P0, R = np.array(est.mean), est.kf.P.copy(), est.kf.R.copy()
    est.fuse(GpsFix(0.0, 12.1, -3.2, -11.0, 1.5), -3.1)  # compass across ±π

    x, y, th, we, wn = m
    c, s = math.cos(th), math.sin(th)
    F = np.eye(5)
    F[0, 2], F[0, 3], F[1, 2], F[1, 4] = -va * s * T, T, va * c * T, T
    P = F @ P0 @ F.T + np.diag([Q_POS, Q_POS, Q_HEADING, Q_WIND, Q_WIND]) * T
    H = np.array([[1, 0, L * va * s, -L, 0], [0, 1, -L * va * c, 0, -L],
                  [0, 0, -va * s, 1, 0], [0, 0, va * c, 0, 1], [0, 0, 1, 0, 0]], float)
    vg = (va * c + we, va * s + wn)
    z_pred = np.array([x - L * vg[0], y - L * vg[1], vg[0], vg[1], th])
    resid = np.array([12.1, -3.2, -11.0, 1.5, -3.1]) - z_pred
    resid[4] = math.remainder(resid[4], 2 * math.pi)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    want = m + K @ resid
    want[2] = math.remainder(want[2], 2 * math.pi)
    I_KH = np.eye(5) - K @ H
    assert np.allclose(est.mean, want, rtol=0, atol=1e-9)
    assert np.allclose(est.kf.P, I_KH @ P @ I_KH.T + K @ R @ K.T, rtol=1e-9, atol=1e-12)
    assert abs(resid[4]) < 0.1  # the wrap mattered: the raw difference is ≈ -2π


def test_noise_draws_stay_python_floats(scenario):
    """Gust and GPS noise come out of numpy as floats, so numpy scalars (several times slower
    in scalar arithmetic) never reach the truth state, the fixes or the navigation solution."""
    world = quiet_world(scenario, gps_noise_m=0.5, heading_noise_rad=0.01,
                        wind=WindSpec(1.0, 0.5, gust_sigma_m_s=0.8))
    world.run_for(2.0)
    v = world.vehicles[0]
    fix = v.last_fix
    values = [*v.body.state, *v.body.ground_velocity, fix.x, fix.y, fix.vx, fix.vy, *v.nav()]
    assert {type(c) for c in values} == {float}


@pytest.mark.parametrize("latency, rate_hz, physics_hz", [
    (0.0, 5.0, 50.0), (0.1, 5.0, 50.0), (0.37, 10.0, 120.0), (0.61, 7.0, 50.0),
    (0.1, 50.0, 50.0)])
def test_gps_recording_window_gives_the_full_history_fixes(scenario, monkeypatch, latency,
                                                           rate_hz, physics_hz):
    """The GPS records only around each coming fix's validity time; every fix must be the
    one a receiver remembering every step reports, across a release off the step grid."""
    def fixes(margin_s):
        monkeypatch.setattr(simvehicle, "GPS_RECORD_MARGIN_S", margin_s)
        world = quiet_world(scenario, hold=True, gps_noise_m=0.6, gps_latency_s=latency,
                            gps_rate_hz=rate_hz, physics_hz=physics_hz,
                            wind=WindSpec(1.0, 0.5, gust_sigma_m_s=0.5))
        v = world.vehicles[0]
        v.autopilot.commit_mission(0, (
            home_item(), MissionItem(1, 2, mavlink.MAV_CMD_NAV_DELAY, param1=2.013),
            speed_item(2, 7.0), waypoint(scenario, 3, 200, 60)))
        world.run_for(1.0)
        v.autopilot.arm(True, force=False)
        v.autopilot.set_mode(int(Mode.AUTO))
        got = []
        for _ in range(int(8.0 * physics_hz)):
            world.step()
            if not got or v.last_fix is not got[-1]:
                got.append(v.last_fix)
        return got, world.truth_log(0).x_m

    windowed, x_windowed = fixes(simvehicle.GPS_RECORD_MARGIN_S)
    full, x_full = fixes(1e9)  # records every step
    assert len(windowed) >= 8 * rate_hz - 1
    assert windowed == full
    assert np.array_equal(x_windowed, x_full)
