"""Plan file → timed mission: validation, item layout per dialect, implied timing error."""

from __future__ import annotations

import copy
import datetime as dt
import math

import pytest

from bridge_helpers import RELEASE
from mavlink_bridge.mission import MissionError, build_mission, build_missions, mission_timing
from mavlink_bridge.wire import mavlink
from salvo.geodesy import geodetic_to_enu
from salvo.planfile import PlanFileError, parse_plan

FRACTIONAL = RELEASE + dt.timedelta(seconds=0.4)


@pytest.mark.parametrize("dialect", ["ardupilot", "px4", "generic"])
@pytest.mark.parametrize("release", [RELEASE, FRACTIONAL, RELEASE + dt.timedelta(seconds=0.7)])
def test_implied_timing_error_is_below_a_tenth_of_a_second(plan, dialect, release):
    for m in build_missions(plan, release_utc=release, dialect=dialect).values():
        report = mission_timing(m, plan)
        assert abs(report.error_s) <= 1e-3, report
        assert report.arrival_offset_m < 0.02
        assert report.n_waypoints >= 3


def test_whole_second_release_offset_is_absorbed_by_speed(plan):
    m = build_mission(plan, "A1", release_utc=FRACTIONAL)
    delay = next(i for i in m.items if i.command == mavlink.MAV_CMD_NAV_DELAY)
    assert (delay.param1, delay.param2, delay.param3, delay.param4) == (-1, 12, 0, 0)
    report = mission_timing(m, plan)
    assert report.release_offset_s == pytest.approx(-0.4)
    assert abs(report.error_s) < 1e-3


def test_ardupilot_layout(plan):
    a = plan.by_id("A2")
    m = build_mission(plan, "A2", release_utc=RELEASE)
    cmds = [i.command for i in m.items]
    assert [i.seq for i in m.items] == list(range(len(m.items)))
    assert m.items[0].frame == mavlink.MAV_FRAME_GLOBAL  # home
    assert cmds[1:5] == [mavlink.MAV_CMD_NAV_DELAY, mavlink.MAV_CMD_NAV_WAYPOINT,
                         mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_CMD_NAV_LOITER_TURNS]
    loiter = m.items[4]
    assert loiter.param1 == a.orbit.count == 2
    # cw → positive; whole metres (11, since 12 m would need more than v_max)
    assert loiter.param3 == 11.0
    speed = m.items[3].param2
    assert speed == pytest.approx(2 * 2 * math.pi * 11 / a.orbit.time_s, rel=1e-6)
    assert plan.limits.v_min_m_s <= speed <= plan.limits.v_max_m_s
    assert all(i.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT for i in m.items
               if i.command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TURNS)
               and i.seq > 0)
    # A2 changes planned speed twice (orbit 9.144, 7.0, 5.5, 8.0): at least 4 speed commands
    assert cmds.count(mavlink.MAV_CMD_DO_CHANGE_SPEED) >= 4
    last = m.items[-1]
    e, n, _ = geodetic_to_enu(plan.origin, last.x / 1e7, last.y / 1e7)
    assert math.dist((e, n), a.arrival_point_m) < 0.02
    yaw = math.degrees(math.pi / 2 - a.arrival_heading_rad) % 360
    assert last.param4 == pytest.approx(yaw, abs=1e-4)
    assert all(0 < i.param2 <= 1.0 for i in m.items[1:] if i.command == 16)
    ccw = build_mission(plan, "A1", release_utc=RELEASE)
    assert next(i for i in ccw.items if i.command == 18).param3 < 0


def test_px4_and_generic_have_no_loiter_turns(plan):
    px4 = build_mission(plan, "A1", release_utc=RELEASE, dialect="px4")
    gen = build_mission(plan, "A1", release_utc=RELEASE, dialect="generic")
    for m in (px4, gen):
        assert mavlink.MAV_CMD_NAV_LOITER_TURNS not in [i.command for i in m.items]
        hold = m.items[0 if m is px4 else 1]
        assert hold.command == mavlink.MAV_CMD_NAV_WAYPOINT
        assert hold.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert mavlink.MAV_CMD_NAV_DELAY not in [i.command for i in px4.items]
    assert gen.items[0].command == mavlink.MAV_CMD_NAV_DELAY


def test_same_plan_gives_identical_missions(plan_doc):
    a = build_missions(parse_plan(copy.deepcopy(plan_doc)), release_utc=RELEASE)
    b = build_missions(parse_plan(copy.deepcopy(plan_doc)), release_utc=RELEASE)
    assert a == b


def test_waypoint_spacing_follows_curvature(plan):
    m = build_mission(plan, "A1", release_utc=RELEASE, dialect="px4", sagitta_m=0.25)
    pts = [geodetic_to_enu(plan.origin, i.x / 1e7, i.y / 1e7)[:2] for i in m.items
           if i.command == 16]
    legs = [math.dist(p, q) for p, q in zip(pts, pts[1:], strict=False)]
    # on the 11.64 m orbit a 0.25 m sagitta allows about 2·sqrt(2·R·s) = 4.8 m chords
    assert min(legs) > 0.05 and sorted(legs)[len(legs) // 2] < 6.0
    assert max(legs) <= 60.0


def test_naive_timezone_and_bad_dialect_are_errors(plan):
    with pytest.raises(MissionError, match="timezone"):
        build_mission(plan, "A1", release_utc=dt.datetime(2025, 1, 1))
    with pytest.raises(MissionError, match="dialect"):
        build_mission(plan, "A1", release_utc=RELEASE, dialect="inav")
    with pytest.raises(PlanFileError, match="no aircraft 'Z9'"):
        build_mission(plan, "Z9", release_utc=RELEASE)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(schema="other"), "schema"),
    (lambda d: d["aircraft"][0].pop("orbit"), r"aircraft\[0\]\.orbit: missing"),
    (lambda d: d["aircraft"][1]["trajectory"]["t_s"].__setitem__(5, 0.0), "strictly"),
    (lambda d: [d["aircraft"][0]["trajectory"][k].__delitem__(slice(3, 5)) for k in
                ("t_s", "x_m", "y_m", "heading_rad", "speed_m_s", "heading_rate_rad_s",
                 "phase", "gamma_rad_s2", "accel_m_s2")], "10 Hz"),
    (lambda d: d["aircraft"][0]["start"].update(x_m=99.0), "from the start pose"),
    (lambda d: d["aircraft"][2]["orbit"].update(count=1.5), "whole number"),
    (lambda d: d["aircraft"][0]["trajectory"]["x_m"].pop(), "samples"),
])
def test_plan_validation_names_the_field(plan_doc, edit, message):
    doc = copy.deepcopy(plan_doc)
    edit(doc)
    with pytest.raises(PlanFileError, match=message):
        parse_plan(doc, source="p.json")


def test_transit_mission_is_waypoints_only_from_after_the_orbit(plan):
    from mavlink_bridge.mission import build_transit_mission

    a = next(a for a in plan.aircraft if a.orbit.count > 0)
    m = build_transit_mission(plan, a.id, extend_m=100.0)
    assert m.items[0].frame == mavlink.MAV_FRAME_GLOBAL  # home
    assert {it.command for it in m.items[1:]} == {mavlink.MAV_CMD_NAV_WAYPOINT}
    pts = [geodetic_to_enu(plan.origin, it.x * 1e-7, it.y * 1e-7)[:2] for it in m.items[1:]]
    tr = a.trajectory
    k = int((tr.t_s < a.orbit.time_s).sum())
    # the first waypoint is on the transit, past the start pose (the vehicle is there)
    assert math.dist(pts[0], a.start_m) > 0.5
    assert min(math.dist(pts[0], (x, y)) for x, y in zip(tr.x_m[k:], tr.y_m[k:],
                                                          strict=True)) < 0.1
    # the arrival point, then one waypoint 100 m beyond it along the arrival heading
    assert math.dist(pts[-2], a.arrival_point_m) < 0.1
    h = a.arrival_heading_rad
    beyond = (a.arrival_point_m[0] + 100 * math.cos(h), a.arrival_point_m[1] + 100 * math.sin(h))
    assert math.dist(pts[-1], beyond) < 0.1
    assert build_transit_mission(plan, a.id).items == build_transit_mission(plan, a.id).items
