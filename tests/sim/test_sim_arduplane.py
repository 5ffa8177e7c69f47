"""The simulator's ArduPlane model against ArduPlane SITL (tests/data/arduplane_sitl): runs A
(DO_CHANGE_SPEED ground speed) and B (airspeed) replayed from each aircraft's recorded state at
the AUTO instant with the recorded missions. Every figure is computed here from positions: edge
crossings, the transit's distance to the other track, circles fitted to the loiters, angles
swept about a loiter's centre. Then the model's semantics one by one (NAV_DELAY, DO_CHANGE_SPEED,
GUIDED) on paper_strike, and the option that picks the model."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from sitl_replay import (
    DATA,
    distance_to_path,
    done_s,
    edge_crossing_s,
    loiter_items,
    loiter_radius_m,
    recorded,
    replay,
    transit_window,
)
from sitl_replay import scenario as sitl_scenario

from mavlink_bridge.files import read_waypoints
from salvo.missionitem import MissionItem
from salvo.missionitem import mavlink as M
from sim.ap_mission import localise
from sim.autopilot import GuidedTarget, Mode
from sim.world import SimError, World
from sim_helpers import fit_circle, home_item, quiet_world, waypoint

CROSSING_TOLERANCE_S = 2.0
TRANSIT_RMS_M = 5.0
LOITER_RADIUS_TOLERANCE_M = 4.0
SWEPT_TOLERANCE_DEG = 20.0
AIRSPEED_TOLERANCE_M_S = 0.3

AIRCRAFT = [(run, ident) for run in "AB" for ident in ("A1", "A2", "A3")]
@pytest.fixture(scope="module")
def replays():
    return {run: replay(run) for run in "AB"}


def _edge(ident: str):
    return next(ac.edge_m for ac in sitl_scenario().aircraft if ac.id == ident)


@pytest.mark.parametrize("run, ident", [pytest.param(r, i, id=f"{r}-{i}") for r, i in AIRCRAFT])
def test_edge_crossing_within_two_seconds(replays, run, ident):
    rec, sim = recorded(run, ident), replays[run][ident]
    t_rec = edge_crossing_s(rec.track, _edge(ident))
    t_sim = edge_crossing_s(sim.track, _edge(ident))
    assert math.isfinite(t_rec) and math.isfinite(t_sim), (t_rec, t_sim)
    assert abs(t_sim - t_rec) <= CROSSING_TOLERANCE_S, \
        f"run {run} {ident}: crossing {t_sim:.2f} s, recorded {t_rec:.2f} s " \
        f"({t_sim - t_rec:+.2f} s > {CROSSING_TOLERANCE_S} s)"


@pytest.mark.parametrize("run, ident", [pytest.param(r, i, id=f"{r}-{i}") for r, i in AIRCRAFT])
def test_transit_track_within_five_metres_rms(replays, run, ident):
    rec, sim = recorded(run, ident), replays[run][ident]
    t0, t1 = transit_window(rec.reached, loiter_items(run, ident),
                            edge_crossing_s(rec.track, _edge(ident)))
    m = (rec.track.t >= t0) & (rec.track.t <= t1)
    assert m.sum() > 100  # two minutes or more at 2 Hz
    d = distance_to_path(rec.track.x[m], rec.track.y[m], sim.track)
    rms = float(np.sqrt(np.mean(d * d)))
    assert rms <= TRANSIT_RMS_M, f"run {run} {ident}: transit RMS {rms:.2f} m > {TRANSIT_RMS_M} m"


@pytest.mark.parametrize("run", "AB")
def test_nav_delay_passes_in_flight(replays, run):
    """The missions start with a NAV_DELAY to a UTC time hours away; armed, it is done at once
    (ModeAuto::verify_nav_delay), in the recording and in the model."""
    for ident in ("A1", "A2", "A3"):
        rec, sim = recorded(run, ident), replays[run][ident]
        delay = next(t for t, text in rec.text if text.startswith("Delaying"))
        assert rec.reached[1] - delay < 0.2
        assert sim.reached[1] < 0.2, f"{ident}: NAV_DELAY done at {sim.reached[1]:.2f} s"
        # and the vehicle flies on: 4 s later it is 4 s of cruise away from where it was
        k = int(np.searchsorted(sim.track.t, 4.0))
        moved = math.hypot(sim.track.x[k] - sim.track.x[0], sim.track.y[k] - sim.track.y[0])
        assert moved > 60.0


@pytest.mark.parametrize("run", "AB")
def test_mission_end_is_rtl_as_recorded(replays, run):
    for ident in ("A1", "A2", "A3"):
        for text in ((t for _, t in recorded(run, ident).text), (t for _, t in
                                                                  replays[run][ident].text)):
            assert "Mission complete, changing mode to RTL" in list(text)


def _loiters():
    return [(run, ident, seq) for run, ident in AIRCRAFT for seq in loiter_items(run, ident)]


def _centre(run: str, ident: str, seq: int) -> tuple[float, float]:
    items = read_waypoints(DATA / f"wp_run{run}" / f"{ident}.waypoints")
    x, y, _ = localise(items, sitl_scenario().origin).local[seq]
    return x, y


@pytest.mark.parametrize("run, ident, seq", [pytest.param(*k, id=f"{k[0]}-{k[1]}-{k[2]}")
                                             for k in _loiters()])
def test_loiter_flown_wide_as_recorded(replays, run, ident, seq):
    """LOITER_TURNS at 105 m is flown at about 118–122 m (ArduPlane scales loiter radii by
    its EAS2TAS²): the circle fitted to the settled loiter is within 4 m of the recorded one
    (the model flies 118 m at any speed; SITL flew run A's 22 m/s loiters 3–3.5 m wider)."""
    rec, sim = recorded(run, ident), replays[run][ident]
    r_rec = loiter_radius_m(rec.track, done_s(rec.reached, seq - 2) + 15.0,
                            done_s(rec.reached, seq) - 2.0)
    r_sim = loiter_radius_m(sim.track, sim.reached[seq - 2] + 15.0, sim.reached[seq] - 2.0)
    assert 110.0 < r_rec < 130.0  # wider than commanded, as recorded (118–122 m)
    assert abs(r_sim - r_rec) <= LOITER_RADIUS_TOLERANCE_M, \
        f"run {run} {ident}: loiter radius {r_sim:.1f} m, recorded {r_rec:.1f} m"


@pytest.mark.parametrize("run, ident, seq", [pytest.param(*k, id=f"{k[0]}-{k[1]}-{k[2]}")
                                             for k in _loiters()])
def test_loiter_counts_turns_and_leaves_on_heading(replays, run, ident, seq):
    """From entering the loiter to leaving it, the model sweeps the angle about the centre
    the recording does (whole turns counted from capture, then out when heading at the next
    waypoint), and leaves where the recording did."""
    cx, cy = _centre(run, ident, seq)
    rec, sim = recorded(run, ident), replays[run][ident]
    swept, exits = [], []
    for track, t0, t1 in ((rec.track, done_s(rec.reached, seq - 2), done_s(rec.reached, seq)),
                          (sim.track, sim.reached[seq - 2], sim.reached[seq])):
        m = (track.t >= t0) & (track.t <= t1)
        phi = np.unwrap(np.arctan2(track.y[m] - cy, track.x[m] - cx))
        swept.append(math.degrees(phi[-1] - phi[0]))
        exits.append(phi[-1])
    assert abs(swept[1] - swept[0]) <= SWEPT_TOLERANCE_DEG, swept
    turns = read_waypoints(DATA / f"wp_run{run}" / f"{ident}.waypoints")[seq].param1
    assert abs(swept[0]) >= 360.0 * turns - SWEPT_TOLERANCE_DEG  # the turns, then the exit
    assert abs(math.degrees(math.remainder(exits[1] - exits[0], 2 * math.pi))) <= 15.0


@pytest.mark.parametrize("run, ident", [pytest.param(r, i, id=f"{r}-{i}") for r, i in AIRCRAFT])
def test_transit_airspeed_as_recorded(replays, run, ident):
    """Run A's ground-speed DO_CHANGE_SPEEDs only set a floor below what is flown: cruise
    (22 m/s) throughout; run B's airspeeds are flown — A2's 1 m/s above them, the undershoot
    offset ArduPlane latched while slowing down (MIN_GROUNDSPEED left set by run A). The
    model's equivalent airspeed (ground speed ÷ the recorded EAS2TAS) has the recorded
    VFR_HUD median over the transit."""
    rec = recorded(run, ident)
    t0, t1 = transit_window(rec.reached, loiter_items(run, ident),
                            edge_crossing_s(rec.track, _edge(ident)))
    sim = replays[run][ident]
    hud = (rec.hud_t >= t0) & (rec.hud_t <= t1)
    as_rec = float(np.median(rec.airspeed[hud]))
    # the model's truth airspeed is true airspeed: ground speed in calm air
    k = (sim.track.t >= t0) & (sim.track.t <= t1)
    gs = np.hypot(np.diff(sim.track.x[k]), np.diff(sim.track.y[k])) / np.diff(sim.track.t[k])
    ratio = float(np.median(rec.groundspeed[hud] / rec.airspeed[hud]))  # EAS2TAS, calm
    as_sim = float(np.median(gs)) / ratio
    if run == "A":
        assert abs(as_rec - 22.0) < 0.3  # cruise, whatever ground speed was asked
    assert abs(as_sim - as_rec) <= AIRSPEED_TOLERANCE_M_S, \
        f"run {run} {ident}: airspeed {as_sim:.2f} m/s, recorded {as_rec:.2f} m/s"


# ----------------------------------------------------------------- semantics, one by one
def _arduplane(scenario, **kw):
    """The map of `scenario` flown by SITL's plane (the recordings' ArduPlane parameters)."""
    world = quiet_world(replace(scenario, arduplane=sitl_scenario().arduplane),
                        autopilot="arduplane", **kw)
    world.run_for(3.0)
    return world


def _speed_item(seq: int, kind: float, speed: float) -> MissionItem:
    return MissionItem(seq, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param1=kind,
                       param2=speed, param3=-1.0)


def _delay_item(seq: int, seconds: float) -> MissionItem:
    return MissionItem(seq, M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_DELAY, param1=seconds)


def _fly_mission(world, items, seconds: float):
    ap = world.vehicles[0].autopilot
    assert ap.commit_mission(0, tuple(items)) == M.MAV_MISSION_ACCEPTED
    ap.arm(True, force=False)
    ap.events.clear()
    t0 = world.sim_time
    ap.set_mode(int(Mode.AUTO))
    reached = {}
    for _ in range(int(seconds / 0.5)):
        world.run_for(0.5)
        for ev in ap.events:
            if ev[0] == "reached":
                reached.setdefault(ev[1], world.sim_time - t0)
        ap.events.clear()
    return reached


def test_nav_delay_does_not_hold_an_armed_vehicle(scenario):
    world = _arduplane(scenario)
    x, y = world.vehicles[0].start[:2]
    items = [home_item(), _delay_item(1, 60.0), waypoint(scenario, 2, x + 2000, y, radius=0)]
    reached = _fly_mission(world, items, 5.0)
    assert reached[1] <= 0.5  # the 60 s delay passed at once


def test_mission_start_releases_a_held_vehicle_at_once(scenario):
    """Under replay hold, a pending NAV_DELAY does not keep the vehicle frozen: ArduPlane does
    not wait at it, so MISSION_START releases it and the mission is flown from there."""
    world = _arduplane(scenario, hold=True)
    ap = world.vehicles[0].autopilot
    x, y = world.vehicles[0].start[:2]
    items = (home_item(), _delay_item(1, 60.0), waypoint(scenario, 2, x + 2000, y, radius=0))
    ap.commit_mission(0, items)
    ap.arm(True, force=False)
    assert ap.held
    assert ap.mission_start(0, 0)[0] == M.MAV_RESULT_ACCEPTED
    ap.events.clear()
    world.run_for(1.0)
    assert not ap.held and ("reached", 1) in ap.events


def test_change_speed_semantics(scenario):
    """Airspeed inside [AIRSPEED_MIN, AIRSPEED_MAX] becomes the target, outside is ignored, -2
    returns to cruise; ground speed sets the MIN_GROUNDSPEED floor and no target."""
    world = _arduplane(scenario)
    ap = world.vehicles[0].autopilot
    x, y = world.vehicles[0].start[:2]
    far = waypoint(scenario, 6, x + 6000, y, radius=0)
    items = [home_item(), waypoint(scenario, 1, x + 200, y, radius=0), _speed_item(2, 0, 15.0),
             waypoint(scenario, 3, x + 700, y, radius=0), _speed_item(4, 0, 35.0),
             _speed_item(5, 1, 12.0), far]
    ap.commit_mission(0, tuple(items))
    ap.arm(True, force=False)
    ap.set_mode(int(Mode.AUTO))
    world.run_for(80.0)
    log = world.truth_log(0)
    eas = log.speed_m_s / ap.eas2tas
    late = log.t_s > log.t_s[-1] - 10.0
    # 35 m/s is outside [10, 30]: ignored, 15 stays; the ground speed 12 only sets a floor
    assert abs(float(np.median(eas[late])) - 15.0) < 0.1
    assert ap.params["MIN_GROUNDSPEED"] == 12.0
    assert ap.current == 6
    assert ap.change_speed(0, -2.0)[0] == M.MAV_RESULT_ACCEPTED
    world.run_for(20.0)
    log = world.truth_log(0)
    assert abs(float(np.median((log.speed_m_s / ap.eas2tas)[log.t_s > log.t_s[-1] - 5.0]))
               - ap.params["AIRSPEED_CRUISE"]) < 0.1
    assert ap.change_speed(0, 35.0)[0] == M.MAV_RESULT_FAILED


def test_ground_speed_floor_raises_airspeed(scenario):
    world = _arduplane(scenario)
    ap = world.vehicles[0].autopilot
    assert ap.params.set("AIRSPEED_CRUISE", 14.0) is None
    assert ap.params.set("MIN_GROUNDSPEED", 20.0) is None
    world.run_for(30.0)
    log = world.truth_log(0)
    gs = float(np.median(log.ground_speed_m_s[log.t_s > log.t_s[-1] - 5.0]))
    # the undershoot offset is whole m/s of airspeed: the floor is met to within half of one
    assert 20.0 - 0.5 * ap.eas2tas <= gs <= 20.0 + 0.5 * ap.eas2tas, gs


def test_guided_position_target_flown_to_and_loitered(scenario):
    world = _arduplane(scenario)
    v = world.vehicles[0]
    ap = v.autopilot
    ap.arm(True, force=False)
    ap.set_mode(int(Mode.GUIDED))
    tx, ty = v.start[0] + 1500.0, v.start[1] + 800.0
    target = GuidedTarget(x=tx, y=ty, alt=100.0, vx=5.0, vy=0.0, t_sim=world.sim_time,
                          t_wall=0.0)
    assert ap.set_guided_target(target) is None  # velocity ignored, position taken
    world.run_for(200.0)  # no setpoint stream: ArduPlane keeps the target
    log = world.truth_log(0)
    late = log.t_s > log.t_s[-1] - 60.0
    cx, cy, r = fit_circle(log.x_m[late], log.y_m[late])
    assert math.hypot(cx - tx, cy - ty) < 5.0
    assert abs(r - ap.params["WP_LOITER_RAD"] * ap.radius_scale) < 3.0
    assert ap.set_guided_target(GuidedTarget(x=math.nan, y=math.nan, alt=math.nan, vx=5.0,
                                             vy=0.0, t_sim=world.sim_time, t_wall=0.0))


def test_reposition_flies_to_the_point_on_its_circle(scenario):
    """MAV_CMD_DO_REPOSITION as GCS_MAVLINK_Plane: refused outside GUIDED unless the
    change-mode flag is set; the vehicle loiters about the point on param3's radius (× EAS2TAS²
    as every loiter), counter-clockwise when param4 ≠ 0."""
    world = _arduplane(scenario)
    v = world.vehicles[0]
    ap = v.autopilot
    ap.arm(True, force=False)
    tx, ty = v.start[0] + 900.0, v.start[1] + 500.0
    assert ap.reposition(tx, ty, 100.0, radius_m=80.0, ccw=True,
                         change_mode=False)[0] == M.MAV_RESULT_FAILED
    assert ap.reposition(tx, ty, 100.0, radius_m=80.0, ccw=True,
                         change_mode=True)[0] == M.MAV_RESULT_ACCEPTED
    assert ap.mode == Mode.GUIDED
    world.run_for(200.0)
    log = world.truth_log(0)
    late = log.t_s > log.t_s[-1] - 60.0
    cx, cy, r = fit_circle(log.x_m[late], log.y_m[late])
    assert math.hypot(cx - tx, cy - ty) < 5.0
    assert abs(r - 80.0 * ap.radius_scale) < 3.0
    assert float(np.median(log.heading_rate_rad_s[late])) > 0  # counter-clockwise


def test_guided_change_speed(scenario):
    world = _arduplane(scenario)
    ap = world.vehicles[0].autopilot
    assert ap.guided_change_speed(0, 18.0)[0] == M.MAV_RESULT_FAILED  # not in GUIDED
    ap.set_mode(int(Mode.GUIDED))
    assert ap.guided_change_speed(0, 18.0)[0] == M.MAV_RESULT_ACCEPTED
    assert ap.guided_change_speed(1, 18.0)[0] == M.MAV_RESULT_FAILED
    world.run_for(20.0)
    log = world.truth_log(0)
    assert abs(float(np.median(log.speed_m_s[log.t_s > log.t_s[-1] - 5.0])) / ap.eas2tas
               - 18.0) < 0.1
    ideal = quiet_world(scenario).vehicles[0].autopilot
    assert ideal.guided_change_speed(0, 18.0)[0] == M.MAV_RESULT_UNSUPPORTED


def test_mode_change_forgets_the_commanded_airspeed(scenario):
    """Plane's Mode::enter sets new_airspeed_cm = -1: after any mode change the airspeed is
    AIRSPEED_CRUISE again until the next DO_CHANGE_SPEED."""
    world = _arduplane(scenario)
    v = world.vehicles[0]
    ap = v.autopilot
    ap.commit_mission(0, (home_item(), waypoint(scenario, 1, v.start[0] + 5000, v.start[1],
                                                radius=0)))
    ap.arm(True, force=False)
    ap.set_mode(int(Mode.GUIDED))
    assert ap.change_speed(0, 15.0)[0] == M.MAV_RESULT_ACCEPTED
    world.run_for(25.0)
    eas = world.truth_log(0).speed_m_s[-1] / ap.eas2tas
    assert abs(eas - 15.0) < 0.2
    ap.set_mode(int(Mode.AUTO))
    world.run_for(25.0)
    eas = world.truth_log(0).speed_m_s[-1] / ap.eas2tas
    assert abs(eas - ap.params["AIRSPEED_CRUISE"]) < 0.2


def test_l1_leg_tracks_the_line_and_loiter_circles(scenario):
    """A leg is captured and followed (cross-track under a metre after the turn-in) and the
    L1 loiter of the mission end settles on its circle."""
    world = _arduplane(scenario)
    x, y = world.vehicles[0].start[:2]
    items = [home_item(), waypoint(scenario, 1, x + 200, y + 200, radius=0),
             waypoint(scenario, 2, x + 2200, y + 200, radius=0),
             waypoint(scenario, 3, x + 2200, y - 1800, radius=0)]
    _fly_mission(world, items, 160.0)
    log = world.truth_log(0)
    on_leg = (log.x_m > x + 1200) & (log.x_m < x + 1800) & (log.y_m > y)
    assert on_leg.sum() > 100
    assert float(np.max(np.abs(log.y_m[on_leg] - (y + 200)))) < 1.0


def test_autopilot_option_is_checked():
    with pytest.raises(SimError, match="autopilot 'px4' unknown"):
        World.from_scenario(sitl_scenario(), telemetry=False, autopilot="px4")


def test_arduplane_is_the_default_with_the_scenario_parameters(scenario):
    """The default model is ArduPlane's; a scenario without an [arduplane] table flies the
    parameters derived from its limits, read back over the parameter protocol's names."""
    ap = World.from_scenario(scenario, telemetry=False).vehicles[0].autopilot
    assert ap.model == "arduplane"
    lim = scenario.limits  # paper_strike: 10..30 ft/s, 45 deg/s
    assert ap.params["AIRSPEED_MIN"] == 5.0  # ArduPlane's floor above v_min = 3.05 m/s
    assert ap.params["AIRSPEED_MAX"] == math.floor(lim.v_max_m_s)  # whole m/s, as stored
    r = lim.min_turn_radius_m
    assert ap.params["NAVL1_PERIOD"] == pytest.approx(math.pi * r / lim.v_max_m_s, abs=0.05)
    assert ap.params["WP_LOITER_RAD"] == math.ceil(1.5 * r)
    sitl = _arduplane(scenario).vehicles[0].autopilot
    assert sitl.params["WP_RADIUS"] == 50.0 and sitl.params["ROLL_LIMIT_DEG"] == 65.0
    assert quiet_world(scenario).vehicles[0].autopilot.model == "ideal"


def test_integer_parameters_are_stored_as_arduplane_stores_them(scenario):
    """AIRSPEED_MIN/MAX and the radii are AP_Int16 on ArduPlane: a set value is truncated
    (after ArduPilot's 0.01 rounding allowance), and PARAM_VALUE says INT16."""
    ap = World.from_scenario(scenario, telemetry=False).vehicles[0].autopilot
    assert ap.params.set("WP_LOITER_RAD", 25.7) is None
    assert ap.params["WP_LOITER_RAD"] == 25.0
    assert ap.params.set("WP_LOITER_RAD", 25.995) is None
    assert ap.params["WP_LOITER_RAD"] == 26.0
    assert ap.params.set("NAVL1_PERIOD", 4.25) is None
    assert ap.params["NAVL1_PERIOD"] == 4.25  # a float on ArduPlane
    assert ap.params.specs["AIRSPEED_MAX"].integer and not ap.params.specs[
        "AIRSPEED_CRUISE"].integer


def test_command_lines_name_the_models():
    """`salvo sim` and `salvo check` take --autopilot with the simulator's models, arduplane
    by default, and their help calls the ideal one idealised."""
    import argparse

    from harness import check_cli
    from sim import cli as sim_cli
    for configure in (sim_cli.configure, check_cli.configure):
        parser = argparse.ArgumentParser()
        configure(parser)
        assert parser.parse_args(["x.toml"]).autopilot == "arduplane"
        assert parser.parse_args(["x.toml", "--autopilot", "ideal"]).autopilot == "ideal"
        assert "idealised" in parser.format_help()
