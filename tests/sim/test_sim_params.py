"""PARAM protocol values change what the simulated vehicle flies (AFAP worlds, no sockets),
inconsistent limits are refused, and a PARAM_SET over UDP is echoed by PARAM_VALUE."""

from __future__ import annotations

import math

import numpy as np

from salvo.missionitem import mavlink as M
from sim.autopilot import Mode
from sim_helpers import fit_circle, quiet_world


def window(log, seconds: float):
    """Mask of the last `seconds` of a truth log."""
    return log.t_s > log.t_s[-1] - seconds


def test_cruise_speed_param_flown_in_loiter(scenario):
    world = quiet_world(scenario, seed=4)
    ap = world.vehicles[0].autopilot
    world.run_for(20.0)
    before = world.truth_log(0)
    v0 = float(np.median(before.speed_m_s[window(before, 10.0)]))
    assert abs(v0 - ap.params["AIRSPEED_CRUISE"]) < 0.05  # flying the default cruise
    new = round(0.5 * (ap.params["AIRSPEED_MIN"] + ap.params["AIRSPEED_MAX"]), 2)
    assert ap.params.set("AIRSPEED_CRUISE", new) is None
    world.run_for(30.0)
    log = world.truth_log(0)
    assert ap.mode == Mode.LOITER
    assert abs(float(np.median(log.speed_m_s[window(log, 15.0)])) - new) < 0.05


def test_change_speed_overrides_cruise_param_until_reset(scenario):
    world = quiet_world(scenario, seed=4)
    ap = world.vehicles[0].autopilot
    lo, hi = ap.params["AIRSPEED_MIN"], ap.params["AIRSPEED_MAX"]
    override, cruise = lo + 1.0, 0.5 * (lo + hi)
    world.run_for(5.0)
    assert ap.change_speed(0, override)[0] == M.MAV_RESULT_ACCEPTED
    assert ap.params.set("AIRSPEED_CRUISE", cruise) is None
    world.run_for(25.0)
    log = world.truth_log(0)
    assert abs(float(np.median(log.speed_m_s[window(log, 10.0)])) - override) < 0.05
    assert ap.change_speed(0, -2.0)[0] == M.MAV_RESULT_ACCEPTED  # back to AIRSPEED_CRUISE
    world.run_for(25.0)
    log = world.truth_log(0)
    assert abs(float(np.median(log.speed_m_s[window(log, 10.0)])) - cruise) < 0.05
    assert ap.params.set("AIRSPEED_CRUISE", lo + 2.0) is None  # followed again after the reset
    world.run_for(25.0)
    log = world.truth_log(0)
    assert abs(float(np.median(log.speed_m_s[window(log, 10.0)])) - (lo + 2.0)) < 0.05


def test_loiter_radius_param_resizes_current_loiter(scenario):
    world = quiet_world(scenario, seed=4)
    ap = world.vehicles[0].autopilot
    world.run_for(40.0)
    log = world.truth_log(0)
    _, _, r0 = fit_circle(log.x_m[window(log, 20.0)], log.y_m[window(log, 20.0)])
    assert abs(r0 - ap.params["WP_LOITER_RAD"]) < 0.3
    new = ap.params["WP_LOITER_RAD"] + 15.0
    assert ap.params.set("WP_LOITER_RAD", new) is None
    world.run_for(80.0)
    log = world.truth_log(0)
    late = window(log, 40.0)
    cx, cy, r = fit_circle(log.x_m[late], log.y_m[late])
    assert ap.mode == Mode.LOITER
    assert abs(r - new) < 0.3
    assert np.ptp(np.hypot(log.x_m[late] - cx, log.y_m[late] - cy)) < 0.6


def test_rtl_radius_param_resizes_rtl_circle(scenario):
    world = quiet_world(scenario, seed=4)
    ap = world.vehicles[0].autopilot
    assert ap.set_mode(int(Mode.RTL))[0] == M.MAV_RESULT_ACCEPTED
    world.run_for(60.0)
    new = ap.params["WP_LOITER_RAD"] + 12.0
    assert ap.params.set("RTL_RADIUS", -new) is None  # counter-clockwise
    world.run_for(80.0)
    log = world.truth_log(0)
    late = window(log, 40.0)
    cx, cy, r = fit_circle(log.x_m[late], log.y_m[late])
    assert abs(r - new) < 0.3
    assert math.hypot(cx - ap.home[0], cy - ap.home[1]) < 0.5
    assert np.all(log.heading_rate_rad_s[late] > 0.0)


def test_inconsistent_airspeed_limits_refused(scenario):
    world = quiet_world(scenario, seed=4)
    p = world.vehicles[0].autopilot.params
    lo, hi = p["AIRSPEED_MIN"], p["AIRSPEED_MAX"]
    mid = 0.5 * (lo + hi)
    assert p.set("AIRSPEED_CRUISE", mid) is None
    assert p.set("AIRSPEED_MAX", mid + 0.5) is None  # each in range and still consistent
    err = p.set("AIRSPEED_MIN", mid + 1.0)
    assert err is not None and "AIRSPEED_MIN" in err and "AIRSPEED_MAX" in err
    assert p["AIRSPEED_MIN"] == lo
    assert p.set("AIRSPEED_MIN", mid) is None
    err = p.set("AIRSPEED_MAX", mid - 0.5)
    assert err is not None and "AIRSPEED_MAX" in err
    assert p["AIRSPEED_MAX"] == mid + 0.5 and p["AIRSPEED_MIN"] == mid
    assert p.set("AIRSPEED_MAX", mid) is None  # equal limits are consistent


def test_param_set_over_udp_echoes_and_refuses(rig):
    world, gcs = rig
    p = world.vehicles[0].autopilot.params
    lo, hi = p["AIRSPEED_MIN"], p["AIRSPEED_MAX"]

    def param_set(name: str, value: float) -> float:
        gcs.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        return gcs.recv("PARAM_VALUE", cond=lambda m: m.param_id == name).param_value

    cruise = float(np.float32(0.5 * (lo + hi)))
    assert param_set("AIRSPEED_CRUISE", cruise) == cruise
    assert param_set("AIRSPEED_MAX", cruise) == cruise
    assert param_set("AIRSPEED_MIN", cruise + 0.5) == float(np.float32(lo))  # unchanged value
    gcs.recv("STATUSTEXT", cond=lambda m: "AIRSPEED_MIN" in m.text)
    assert p["AIRSPEED_MIN"] == lo
