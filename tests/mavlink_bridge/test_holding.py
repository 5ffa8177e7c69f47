"""Holding and release: the circle through the start pose, the fitted radius, the choice of the
release epoch (checked feasible and earliest by the test's own computation), the holding arc,
and the MAVLink driver of the keeper against a scripted channel (commands, ACKs, loss,
silence, the release sent early by the measured latency)."""

from __future__ import annotations

import math
import queue

import numpy as np
import pytest

from mavlink_bridge import wire
from mavlink_bridge.holding import (
    Holding,
    arc_schedule,
    choose_epoch,
    fit_circle,
    holding_centre,
    holding_circle,
)
from mavlink_bridge.keeper_link import FleetKeeper
from mavlink_bridge.link import Telemetry
from mavlink_bridge.schedule_keeper import Schedule, ScheduleKeeper
from mavlink_bridge.wire import mavlink
from salvo.geodesy import deg_e7, enu_to_geodetic
from salvo.scenario import Origin


@pytest.mark.parametrize("clockwise", [True, False])
@pytest.mark.parametrize("heading", [0.0, 0.7, -2.5])
def test_holding_circle_passes_through_the_start_pose_along_its_heading(clockwise, heading):
    start, r = (10.0, -20.0), 65.0
    cx, cy = holding_centre(start, heading, r, clockwise)
    assert math.dist((cx, cy), start) == pytest.approx(r)
    # the direction of flight at the start point: the radius vector turned by -90° (cw)
    rx, ry = start[0] - cx, start[1] - cy
    tx, ty = (ry, -rx) if clockwise else (-ry, rx)
    assert math.atan2(ty, tx) == pytest.approx(math.remainder(heading, 2 * math.pi), abs=1e-9)


def _circle_inside_m(centre, r, polygons) -> float:
    """Length [m] of the circle (centre, r) inside any of `polygons` (sampled every 0.1°)."""
    from shapely import contains_xy
    from shapely.geometry import Polygon

    ang = np.linspace(0.0, 2.0 * math.pi, 3600, endpoint=False)
    x, y = centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang)
    inside = np.zeros(len(ang), bool)
    for p in polygons:
        inside |= contains_xy(Polygon(p), x, y)
    return float(inside.mean() * 2.0 * math.pi * r)


def test_holding_side_avoids_a_keepout_on_the_preferred_side():
    """helsinki_block's A4 starts beside a building on its right: the clockwise circle of
    WP_LOITER_RAD (ArduPlane's default side) runs through it, the other side is clear; with
    both clear the preference stands."""
    from salvo.scenario import load_scenario

    sc = load_scenario("helsinki_block")
    a4 = next(a for a in sc.aircraft if a.id == "A4")
    r = 1.15 * sc.arduplane_params(a4).WP_LOITER_RAD  # as ArduPlane flies it, wider
    keepouts = [np.asarray(k.exterior.coords) for k in sc.keepouts]
    inside = {cw: _circle_inside_m(holding_centre(a4.start_m, a4.start_heading_rad, r, cw), r,
                                   keepouts) for cw in (True, False)}
    assert inside[True] > 10.0 and inside[False] == 0.0
    assert holding_circle(a4.start_m, a4.start_heading_rad, r / 1.15, True, keepouts) \
        == (r / 1.15, False)
    assert holding_circle(a4.start_m, a4.start_heading_rad, r / 1.15, False, keepouts) \
        == (r / 1.15, False)
    assert holding_circle((0.0, 0.0), 0.0, 50.0, True, []) == (50.0, True)


def test_holding_shrinks_where_neither_side_fits_wp_loiter_rad():
    """A start pose heading east between two buildings 28 m north and south of its track:
    a circle of 18 m (flown 1.15 × wider) crosses one of them on either side; the widest
    commanded radius down to R = 11.46 m whose flown circle clears both is chosen, on the
    preferred side, and it is the widest: 0.5 m more crosses."""
    from shapely.geometry import Point, Polygon

    keepouts = [np.array([[-60.0, 28.0], [60.0, 28.0], [60.0, 50.0], [-60.0, 50.0]]),
                np.array([[-60.0, -28.0], [60.0, -28.0], [60.0, -50.0], [-60.0, -50.0]])]
    walls = Polygon(keepouts[0]).union(Polygon(keepouts[1]))

    def clear(r, cw):
        flown = 1.15 * r
        return not Point(holding_centre((0.0, 0.0), 0.0, flown, cw)).buffer(flown) \
            .exterior.intersects(walls)

    assert not clear(18.0, True) and not clear(18.0, False)
    r, cw = holding_circle((0.0, 0.0), 0.0, 18.0, True, keepouts, min_radius_m=11.46)
    assert cw is True and 11.46 <= r < 18.0
    assert clear(r, cw) and not clear(r + 0.5, cw) and not clear(r + 0.5, not cw)
    # nothing fits down to the floor: the least-crossing circle, never below it
    r, _ = holding_circle((0.0, 0.0), 0.0, 18.0, True, keepouts, min_radius_m=16.0)
    assert r >= 16.0


def test_fit_circle_recovers_the_flown_radius():
    rng = np.random.default_rng(3)
    a = np.linspace(0.0, 2 * math.pi, 200)
    x = 100.0 + 67.3 * np.cos(a) + rng.normal(0, 0.3, a.size)
    y = -50.0 + 67.3 * np.sin(a) + rng.normal(0, 0.3, a.size)
    cx, cy, r = fit_circle(x, y)
    assert (cx, cy, r) == pytest.approx((100.0, -50.0, 67.3), abs=0.1)


def test_arc_to_the_exit_in_the_direction_of_flight():
    h = Holding((0.0, 0.0), 50.0, True, (0.0, 50.0))
    assert h.to_exit_m(0.0, 50.0) == pytest.approx(0.0)
    # clockwise from the west point to the north point is a quarter turn
    assert h.to_exit_m(-50.0, 0.0) == pytest.approx(50.0 * math.pi / 2)
    assert Holding((0.0, 0.0), 50.0, False, (0.0, 50.0)).to_exit_m(-50.0, 0.0) \
        == pytest.approx(50.0 * 3 * math.pi / 2)
    sched = arc_schedule(h, -50.0, 0.0, 10.0, 40.0, 1)
    assert (sched.x_m[-1], sched.y_m[-1]) == (0.0, 50.0)
    assert sched.end_s == 40.0
    assert sched.s_m[-1] == pytest.approx(50.0 * math.pi / 2 + h.circumference_m, rel=1e-3)
    speeds = np.diff(sched.s_m) / np.diff(sched.t_s)
    assert np.ptp(speeds) < 1e-3 * speeds.mean()


def feasible(t0, now, d, c, off, lo, hi):
    span = t0 + off - now
    ks = range(0, 100)
    return [k for k in ks if lo <= (d + k * c) / span <= hi]


def test_release_epoch_is_feasible_and_the_earliest_on_its_grid():
    d, c, off = [10.0, 300.0, 200.0], [420.0, 410.0, 430.0], [0.0, 32.0, 62.4]
    now = 5.0
    t0, laps = choose_epoch(now, d, c, off, v_lo_m_s=14.0, v_hi_m_s=22.0,
                            v_pref_m_s=[18.0, 18.0, 18.0], lead_min_s=20.0)
    for i in range(3):
        assert laps[i] in feasible(t0, now, d[i], c[i], off[i], 14.0, 22.0)
        v = (d[i] + laps[i] * c[i]) / (t0 + off[i] - now)
        others = feasible(t0, now, d[i], c[i], off[i], 14.0, 22.0)
        assert all(abs(v - 18.0) <= abs((d[i] + k * c[i]) / (t0 + off[i] - now) - 18.0) + 1e-9
                   for k in others)
    assert t0 >= now + 20.0
    earlier = t0 - 0.1
    assert earlier < now + 20.0 or not all(feasible(earlier, now, d[i], c[i], off[i], 14, 22)
                                          for i in range(3))
    with pytest.raises(ValueError):
        choose_epoch(now, d, c, off, v_lo_m_s=14.0, v_hi_m_s=14.001, v_pref_m_s=[14.0] * 3,
                     lead_min_s=1.0, horizon_s=5.0)


# ---------------------------------------------------------------- the MAVLink driver
ORIGIN = Origin(-35.363261, 149.165230, 584.0)


class FakeChannel:
    """A channel whose telemetry the test sets and whose sent frames it reads."""

    def __init__(self, sysid=1):
        self.sysid, self.compid = sysid, 1
        self.records: queue.Queue = queue.Queue()
        self.telemetry = Telemetry(heartbeat=wire.Heartbeat(
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 15, 4))
        self.sent = []

    def send(self, msg):
        self.sent.append(msg)

    def get(self, timeout_s):
        try:
            return self.records.get_nowait()
        except queue.Empty:
            return None

    def at(self, t, x, y):
        lat, lon, _ = enu_to_geodetic(ORIGIN, x, y)
        self.telemetry = Telemetry(heartbeat=self.telemetry.heartbeat, position=
                                   wire.GlobalPosition(t, deg_e7(lat), deg_e7(lon), 100.0,
                                                       0.0, 20.0, 0.0))

    def commands(self, cmd):
        return [m for m in self.sent if m.get_type() == "COMMAND_LONG" and m.command == cmd]


def driver(release_at=None):
    t = np.linspace(0.0, 100.0, 101)
    sched = Schedule.of(t, 20.0 * t, np.zeros_like(t))
    ch = FakeChannel()
    clock = {"t": 0.0}
    fk = FleetKeeper({"A": ch}, {"A": ScheduleKeeper(sched, airspeed_min_m_s=10.0,
                                                     airspeed_max_m_s=30.0)},
                     origin=ORIGIN, clock=lambda: clock["t"],
                     releases=None if release_at is None else {"A": release_at})
    return fk, ch, clock


def run(fk, ch, clock, until, *, ack=True, rtt=0.04, speaks=lambda t: True):
    """Step the driver every 0.01 s of clock; positions on schedule at 10 Hz when `speaks`;
    every command ACKed `rtt` later when `ack`."""
    due = []
    while clock["t"] < until - 1e-9:
        t = round(clock["t"] + 0.01, 6)
        clock["t"] = t
        if abs(t * 10 - round(t * 10)) < 1e-6 and speaks(t):
            ch.at(t, 20.0 * t, 0.0)
        for when, cmd in list(due):
            if when <= t + 1e-9:
                ch.records.put(wire.CommandAck(cmd, mavlink.MAV_RESULT_ACCEPTED))
                due.remove((when, cmd))
        n = len(ch.sent)
        fk.step("A", ch, t)
        if ack:
            due += [(t + rtt, m.command) for m in ch.sent[n:]]


def test_driver_stops_commanding_at_the_end_of_the_schedule():
    """The schedule ends at the arrival (100 s here); ArduPlane then flies its mission's end
    (RTL on SITL) and refuses airspeed commands, so the driver sends none after it."""
    fk, ch, clock = driver()
    run(fk, ch, clock, 104.0)
    speeds = ch.commands(mavlink.MAV_CMD_DO_CHANGE_SPEED)
    assert len(speeds) == pytest.approx(2 * 100, abs=2)  # 2 Hz up to the arrival
    assert fk.vehicles["A"].last_pos_s > 103.0  # still heard after it


def test_driver_commands_airspeed_at_two_hertz_and_counts_acks():
    fk, ch, clock = driver()
    run(fk, ch, clock, 10.0)
    speeds = ch.commands(mavlink.MAV_CMD_DO_CHANGE_SPEED)
    assert len(speeds) == pytest.approx(20, abs=1)
    assert all(m.param1 == 0 and m.param3 == -1 for m in speeds)
    assert all(m.param2 == pytest.approx(20.0, abs=0.05) for m in speeds)
    v = fk.vehicles["A"]
    assert v.accepted == v.sent - (v.pending_s is not None) and v.missing == 0
    assert v.latency_s == pytest.approx(0.02, abs=0.006)


def test_driver_tolerates_loss_and_reports_silence():
    fk, ch, clock = driver()
    run(fk, ch, clock, 5.0, ack=False, speaks=lambda t: t < 2.0 or t > 6.5)
    v = fk.vehicles["A"]
    assert v.missing == v.sent - 1 and v.accepted == 0
    assert any("silent" in e for e in fk.events)
    run(fk, ch, clock, 8.0, ack=False, speaks=lambda t: t < 2.0 or t > 6.5)
    assert any("heard again" in e for e in fk.events)


def test_release_is_sent_early_by_the_measured_latency_and_resent_until_acked():
    fk, ch, clock = driver(release_at=6.0)
    run(fk, ch, clock, 8.0, rtt=0.1)
    v = fk.vehicles["A"]
    modes = ch.commands(mavlink.MAV_CMD_DO_SET_MODE)
    assert len(modes) == 1 and modes[0].param2 == 10  # AUTO
    assert v.release_sent_s == pytest.approx(6.0 - 0.05, abs=0.011)
    fk2, ch2, clock2 = driver(release_at=3.0)
    run(fk2, ch2, clock2, 5.0, ack=False)
    assert len(ch2.commands(mavlink.MAV_CMD_DO_SET_MODE)) == 5  # 3.0, 3.5, … 5.0: none acked


def test_vehicle_positions_go_onto_this_computers_clock_whatever_the_vehicles_utc():
    """A vehicle whose UTC is 2.5 s behind ours (ArduPlane SITL: 1.8–3.2 s) has its
    time_boot mapped onto our clock, not its own UTC: a position stamped now is now."""
    import dataclasses
    import time

    from mavlink_bridge.ground_timing import host_clock_offset_s

    host = time.time()
    boot_s, behind_s = 100.0, 2.5
    vehicle_utc = host - behind_s  # what its SYSTEM_TIME says at boot time boot_s
    t = dataclasses.replace(Telemetry(), clock_offset_s=vehicle_utc - host,
                            boot_to_unix_s=vehicle_utc - boot_s)
    assert boot_s + host_clock_offset_s(t) == pytest.approx(host, abs=1e-6)
    assert boot_s + t.boot_to_unix_s == pytest.approx(host - behind_s)  # its own UTC: late


@pytest.mark.parametrize("rate, refused", [(1.0, False), (1.004, False), (2.0, True),
                                           (0.5, True)])
def test_a_vehicle_clock_off_real_time_is_refused_naming_it(rate, refused):
    """SITL at --speedup 2 was released 30–194 m off its start poses, unnoticed: the ground
    flow now measures each vehicle's time_boot against this computer's clock over the
    holding and refuses a vehicle off real time by more than 1 %."""
    import dataclasses

    from mavlink_bridge.ground_timing import GroundTimingError, check_real_time, clock_mark

    def at(boot_s, local_s):
        return dataclasses.replace(Telemetry(), position=wire.GlobalPosition(
            boot_s, 0, 0, 100.0, 0.0, 0.0, 0.0), position_at=local_s)

    marks = {"A1": clock_mark(at(10.0, 500.0)), "A2": clock_mark(at(20.0, 500.0))}
    later = {"A1": at(70.0, 560.0), "A2": at(20.0 + 60.0 * rate, 560.0)}
    if refused:
        with pytest.raises(GroundTimingError, match=rf"A2: its clock runs {rate:.2f}x real"):
            check_real_time(marks, later)
    else:
        check_real_time(marks, later)
