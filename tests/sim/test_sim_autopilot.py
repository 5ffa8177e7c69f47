"""Autopilot mission executor, modes and guidance properties, flown without sockets (AFAP).

Each test checks the property a mutation of the executor would break: where an item is
reached, how many turns a loiter flies, when a delay releases, what the vehicle circles.
The autopilot's own view is recorded by wrapping `Autopilot.step` on the instance: the
navigation state it decided on and the items it reported reached at that step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from salvo.missionitem import MissionItem, mavlink
from sim.autopilot import MissionState, Mode, delay_release_time
from sim.vehicle import CLIMB_RATE_MAX_M_S, CLIMB_TAU_S, Gps
from sim.world import World
from sim_helpers import fit_circle, home_item, quiet_world, speed_item, waypoint

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DT = 0.02
X0 = Y0 = 60 * 0.3048  # start pose [m], heading east, 30 ft/s, altitude 100 ft
ALT0 = 100 * 0.3048
TURNS = mavlink.MAV_CMD_NAV_LOITER_TURNS
LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME


def calm_world(scenario, **kw) -> World:
    """One vehicle, no sockets, as fast as possible, noise-free sensors, calm air."""
    return quiet_world(scenario, **{"seed": 11, "vehicles": 1, **kw})


class Recorder:
    """Per autopilot step: (t, nav x, nav y) in `rows`; every ("reached", seq) event as
    (seq, t, index into rows) in `reached`."""

    def __init__(self, ap):
        self.rows: list[tuple[float, float, float]] = []
        self.reached: list[tuple[int, float, int]] = []
        inner = ap.step

        def step(t, dt, nav, airspeed, rate):
            n = len(ap.events)
            out = inner(t, dt, nav, airspeed, rate)
            self.rows.append((t, nav.x, nav.y))
            self.reached += [(e[1], t, len(self.rows) - 1) for e in ap.events[n:]
                             if e[0] == "reached"]
            return out

        ap.step = step

    def seqs(self) -> list[int]:
        return [seq for seq, _, _ in self.reached]

    def first(self, seq: int) -> tuple[float, int]:
        """(time, row index) of the first report of item seq."""
        return next((t, k) for s, t, k in self.reached if s == seq)

    def array(self) -> np.ndarray:
        return np.array(self.rows)


def fly(scenario, items, seconds, *, params=None, **kw):
    """Commit `items`, arm, AUTO and MISSION_START from the held start pose; fly `seconds`."""
    world = calm_world(scenario, hold=True, **kw)
    ap = world.vehicles[0].autopilot
    for name, value in (params or {}).items():
        assert ap.params.set(name, value) is None
    ap.commit_mission(0, tuple(items))
    world.run_for(2.0)  # the estimator converges on the frozen pose
    assert ap.arm(True, force=False)[0] == ACCEPTED
    assert ap.set_mode(int(Mode.AUTO))[0] == ACCEPTED
    assert ap.mission_start(0, 0)[0] == ACCEPTED
    rec = Recorder(ap)
    world.run_for(seconds)
    return world, ap, rec


def swept_angle(x, y, cx, cy) -> float:
    """Signed angle [rad, CCW positive] the points sweep about (cx, cy)."""
    phi = np.arctan2(y - cy, x - cx)
    return float(np.sum(np.remainder(np.diff(phi) + math.pi, 2 * math.pi) - math.pi))


def delay_item(seq, p1, p2=-1.0, p3=-1.0, p4=0.0) -> MissionItem:
    return MissionItem(seq, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_NAV_DELAY, param1=p1,
                       param2=p2, param3=p3, param4=p4)


# ----------------------------------------------------------------- NAV_WAYPOINT
def test_waypoint_reached_on_entering_its_own_acceptance_radius(scenario):
    """param2 is the acceptance radius (12 m, not WP_RADIUS = 5 m): reported at the first
    step the vehicle is inside it, never inside it earlier."""
    radius = 12.0
    wx, wy = 150.0, Y0  # straight ahead: the radius is entered before the line abeam
    items = [home_item(), waypoint(scenario, 1, wx, wy, radius=radius),
             waypoint(scenario, 2, 300.0, Y0)]
    world, ap, rec = fly(scenario, items, 25.0)
    assert ap.params["WP_RADIUS"] == 5.0
    rows = rec.array()
    t1, k = rec.first(1)
    d = np.hypot(rows[:, 1] - wx, rows[:, 2] - wy)
    assert d[k] <= radius
    assert np.all(d[:k] > radius)
    # and it is the radius, not the pass-through line, that accepted it: still short of it
    assert rows[k, 1] < wx - 0.9 * radius
    # the truth agrees with the estimate the autopilot used (noise-free sensors)
    log = world.truth_log(0)
    j = np.searchsorted(log.t_s, t1 - 1e-9)
    assert abs(math.hypot(log.x_m[j] - wx, log.y_m[j] - wy) - radius) < 0.5


def test_waypoint_passed_abeam_is_reached_on_crossing_its_normal_line(scenario):
    """A waypoint the vehicle cannot get near (a tight corner it overshoots by ~26 m) is
    still reached: at the step it crosses the line through the waypoint normal to the leg."""
    ax, ay, bx, by = 100.0, Y0, 100.0, Y0 + 30.0  # leg due north from waypoint 1
    items = [home_item(), waypoint(scenario, 1, ax, ay),
             waypoint(scenario, 2, bx, by, radius=5.0), waypoint(scenario, 3, bx, 150.0)]
    _, ap, rec = fly(scenario, items, 30.0)
    assert rec.seqs()[:2] == [1, 2]
    rows = rec.array()
    _, k = rec.first(2)
    ux, uy = (bx - ax) / math.hypot(bx - ax, by - ay), (by - ay) / math.hypot(bx - ax, by - ay)
    past = (rows[:, 1] - bx) * ux + (rows[:, 2] - by) * uy
    assert past[k] > 0 >= past[k - 1]  # crossed the normal line exactly at this step
    assert np.all(past[:k] <= 0)
    d = np.hypot(rows[:, 1] - bx, rows[:, 2] - by)
    assert d[: k + 1].min() > 15.0  # never anywhere near its 5 m radius


# ----------------------------------------------------------------- loiters
@pytest.mark.parametrize("p1, p3", [(2.0, 30.0), (2.7, -30.0)])
def test_loiter_turns_whole_turns_radius_and_direction(scenario, p1, p3):
    """LOITER_TURNS flies floor(param1) whole turns from reaching the circle (2 for 2 and 2.7,
    as ArduPlane), on radius |param3|, clockwise when param3 > 0."""
    cx, cy = 120.0, 60.0
    r = abs(p3)
    # radius=0.0: param2 = 0, no "heading required" wait on leaving the circle
    items = [home_item(), waypoint(scenario, 1, cx, cy, command=TURNS, p1=p1, p3=p3,
                                   radius=0.0),
             waypoint(scenario, 2, 300.0, 60.0)]
    world, ap, rec = fly(scenario, items, 75.0)
    rows = rec.array()
    t1, k = rec.first(1)
    d = np.hypot(rows[:, 1] - cx, rows[:, 2] - cy)
    arrive = int(np.argmax(d <= r + max(2.0, 0.05 * r)))  # "reached the circle"
    assert 0 < arrive < k
    sweep = swept_angle(rows[arrive:k + 1, 1], rows[arrive:k + 1, 2], cx, cy)
    direction = -1.0 if p3 > 0 else 1.0
    assert direction * sweep == pytest.approx(2 * 2 * math.pi, abs=0.05)
    log = world.truth_log(0)
    on = (log.t_s > rows[arrive, 0] + 10.0) & (log.t_s < t1)
    fx, fy, fr = fit_circle(log.x_m[on], log.y_m[on])
    assert math.hypot(fx - cx, fy - cy) < 1.0
    assert fr == pytest.approx(r, abs=0.5)
    assert np.all(np.sign(log.heading_rate_rad_s[on]) == direction)


def test_loiter_time_counts_from_reaching_the_circle(scenario):
    cx, cy, r, hold_s = 120.0, 60.0, 25.0, 15.0
    items = [home_item(), waypoint(scenario, 1, cx, cy, command=LOITER_TIME, p1=hold_s,
                                   p3=-r, radius=0.0),  # param2 0: no heading wait
             waypoint(scenario, 2, 300.0, 60.0)]
    world, ap, rec = fly(scenario, items, 45.0)
    rows = rec.array()
    t1, _ = rec.first(1)
    d = np.hypot(rows[:, 1] - cx, rows[:, 2] - cy)
    t_arrive = rows[np.argmax(d <= r + max(2.0, 0.05 * r)), 0]
    assert t_arrive > rows[0, 0] + 3.0  # it had to fly there first
    assert t1 - t_arrive == pytest.approx(hold_s, abs=0.05)
    log = world.truth_log(0)
    on = (log.t_s > t_arrive + 5.0) & (log.t_s < t1)
    assert fit_circle(log.x_m[on], log.y_m[on])[2] == pytest.approx(r, abs=0.5)


# ----------------------------------------------------------------- NAV_DELAY
def test_delay_relative_releases_param1_seconds_after_it_starts(scenario):
    delay = 4.537  # off the 20 ms step grid
    world = calm_world(scenario, hold=True)
    v = world.vehicles[0]
    ap = v.autopilot
    ap.commit_mission(0, (home_item(), delay_item(1, delay), speed_item(2, 8.0),
                          waypoint(scenario, 3, 200.0, 60.0)))
    world.run_for(2.0)
    assert ap.arm(True, force=False)[0] == ACCEPTED
    started = world.sim_time  # the delay item starts at the next step
    assert ap.set_mode(int(Mode.AUTO))[0] == ACCEPTED
    world.run_for(delay - 1.0)
    assert ap.held and ap.released_at is None
    world.run_for(3.0)
    delay = float(np.float32(delay))  # MAVLink params are float32
    assert ap.released_at == pytest.approx(started + delay, abs=1e-9)
    log = world.truth_log(0)
    frozen = log.t_s <= started + delay + 1e-9
    assert np.all(log.x_m[frozen] == v.start[0]) and np.all(log.y_m[frozen] == v.start[1])
    assert np.any(np.abs(log.t_s - (started + delay)) < 1e-9)  # a step ends at the release
    assert np.all(log.x_m[~frozen] > v.start[0])  # and it flies from then on


def test_delay_absolute_hour_releases_at_that_utc_time(scenario):
    day = 19675 * 86400.0
    epoch = day + 13 * 3600 + 59 * 60 + 55  # sim time 0 is 13:59:55 UTC
    world = calm_world(scenario, hold=True, epoch_utc_s=epoch)
    assert world.epoch_utc_s == epoch
    ap = world.vehicles[0].autopilot
    item = delay_item(1, -1.0, p2=14.0, p3=-1.0, p4=0.25)  # 14:00:00.25 UTC
    ap.commit_mission(0, (home_item(), item, speed_item(2, 8.0),
                          waypoint(scenario, 3, 200.0, 60.0)))
    world.run_for(2.0)
    assert ap.arm(True, force=False)[0] == ACCEPTED
    assert ap.set_mode(int(Mode.AUTO))[0] == ACCEPTED
    assert ap.mission_start(0, 0)[0] == ACCEPTED  # does not release past a pending delay
    world.run_for(2.5)
    assert ap.held
    world.run_for(2.0)
    assert ap.released_at == pytest.approx(5.25, abs=1e-9)
    assert epoch + ap.released_at == pytest.approx(day + 14 * 3600 + 0.25, abs=1e-6)
    # the hour matters (not just the minute and second): 16:00:00.25 is 2 h ahead, and a
    # time of day already past waits for the next day
    later = delay_item(1, -1.0, p2=16.0, p3=0.0, p4=0.25)
    assert delay_release_time(later, now_s=1.0, started_s=1.0,
                              epoch_utc_s=epoch) == pytest.approx(2 * 3600 + 5.25, abs=1e-6)
    past = delay_item(1, -1.0, p2=13.0, p3=30.0, p4=0.0)
    assert delay_release_time(past, now_s=1.0, started_s=1.0,
                              epoch_utc_s=epoch) == pytest.approx(86400 - 1795.0, abs=1e-6)


# ----------------------------------------------------------------- DO_JUMP, mission end
def test_do_jump_repeats_once_then_mission_completes(scenario):
    items = [home_item(), waypoint(scenario, 1, 120.0, Y0, radius=8.0),
             waypoint(scenario, 2, 180.0, 80.0, radius=8.0),
             waypoint(scenario, 3, 120.0, 140.0, radius=8.0),
             MissionItem(4, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_JUMP, param1=2,
                         param2=1),
             waypoint(scenario, 5, 40.0, 140.0, radius=8.0)]
    _, ap, rec = fly(scenario, items, 120.0)
    assert rec.seqs() == [1, 2, 3, 4, 2, 3, 4, 5]
    assert ap.mission_state == MissionState.COMPLETE


def test_after_last_item_loiters_on_last_waypoint_at_wp_loiter_rad(scenario):
    wx, wy, rad = 150.0, Y0, 25.0  # WP_LOITER_RAD off its default (18 m), clockwise (> 0)
    items = [home_item(), waypoint(scenario, 1, wx, wy)]
    world, ap, rec = fly(scenario, items, 75.0, params={"WP_LOITER_RAD": rad})
    t1, _ = rec.first(1)
    assert ap.mission_state == MissionState.COMPLETE
    log = world.truth_log(0)
    late = log.t_s > t1 + 30.0
    cx, cy, r = fit_circle(log.x_m[late], log.y_m[late])
    assert math.hypot(cx - wx, cy - wy) < 0.5
    assert r == pytest.approx(rad, abs=0.3)
    assert np.all(log.heading_rate_rad_s[late] < 0)


# ----------------------------------------------------------------- modes
def test_manual_flies_wings_level(scenario):
    world = calm_world(scenario)
    ap = world.vehicles[0].autopilot
    world.run_for(10.0)  # spawned in LOITER: turning
    assert abs(world.vehicles[0].body.state[3]) > 0.2
    assert ap.set_mode(int(Mode.MANUAL))[0] == ACCEPTED
    world.run_for(15.0)
    log = world.truth_log(0)
    late = log.t_s > 18.0
    assert np.max(np.abs(log.heading_rate_rad_s[late])) < 1e-3
    assert np.ptp(np.unwrap(log.heading_rad[late])) < 2e-3
    # a straight line: no point off the chord by more than a few centimetres
    x, y = log.x_m[late], log.y_m[late]
    ux, uy = x[-1] - x[0], y[-1] - y[0]
    off = ((x - x[0]) * uy - (y - y[0]) * ux) / math.hypot(ux, uy)
    assert np.max(np.abs(off)) < 0.05


def test_circle_mode_turns_on_wp_loiter_rad(scenario):
    world = calm_world(scenario)
    ap = world.vehicles[0].autopilot
    assert ap.params.set("WP_LOITER_RAD", -26.0) is None  # < 0: counter-clockwise
    assert ap.set_mode(int(Mode.CIRCLE))[0] == ACCEPTED
    world.run_for(40.0)
    log = world.truth_log(0)
    late = log.t_s > 15.0
    _, _, r = fit_circle(log.x_m[late], log.y_m[late])
    assert r == pytest.approx(26.0, abs=0.3)
    assert np.all(log.heading_rate_rad_s[late] > 0)


def test_rtl_circles_home(scenario):
    world = calm_world(scenario)
    v = world.vehicles[0]
    ap = v.autopilot
    assert ap.params.set("WP_LOITER_RAD", 22.0) is None
    assert ap.set_mode(int(Mode.MANUAL))[0] == ACCEPTED
    world.run_for(15.0)  # well away from home
    assert v.body.state[0] > 100.0
    assert ap.set_mode(int(Mode.RTL))[0] == ACCEPTED
    world.run_for(70.0)
    log = world.truth_log(0)
    late = log.t_s > 55.0
    cx, cy, r = fit_circle(log.x_m[late], log.y_m[late])
    hx, hy = ap.home
    assert (hx, hy) == (X0, Y0)
    assert math.hypot(cx - hx, cy - hy) < 0.5
    assert r == pytest.approx(22.0, abs=0.3)  # RTL_RADIUS 0: WP_LOITER_RAD
    assert np.all(log.heading_rate_rad_s[late] < 0)


# ----------------------------------------------------------------- altitude
def test_climb_is_first_order_and_rate_limited(scenario):
    target = ALT0 + 20.0
    items = [home_item(), waypoint(scenario, 1, 400.0, Y0, alt=target)]
    world, ap, rec = fly(scenario, items, 30.0)
    t_start = rec.rows[0][0]
    log = world.truth_log(0)
    after = log.t_s >= t_start - 1e-9
    t, h = log.t_s[after], log.alt_m[after]
    assert h[0] == pytest.approx(ALT0)
    rate = np.diff(h) / np.diff(t)
    assert np.max(rate) <= CLIMB_RATE_MAX_M_S + 1e-9
    assert np.min(rate) >= 0.0
    # rate-limited while the error exceeds τ·rate_max, then first order with time constant τ
    knee = CLIMB_TAU_S * CLIMB_RATE_MAX_M_S
    err = target - h
    saturated = err[:-1] > knee + 0.1
    assert np.allclose(rate[saturated], CLIMB_RATE_MAX_M_S)
    k = int(np.argmax(err < knee))
    for lag in (1.0, 3.0, 6.0):
        j = k + int(round(lag / DT))
        want = err[k] * math.exp(-(t[j] - t[k]) / CLIMB_TAU_S)
        assert err[j] == pytest.approx(want, rel=0.02)
    assert t[k] - t[0] == pytest.approx((20.0 - knee) / CLIMB_RATE_MAX_M_S, abs=0.05)
    assert abs(h[-1] - target) < 0.05


# ----------------------------------------------------------------- estimate vs truth
def test_guidance_flies_the_estimate_not_the_truth(scenario, monkeypatch):
    """A GPS reading 15 m east of the truth: the filter believes it is 15 m further east, so
    circling home in its estimate puts the true circle 15 m west of home."""
    bias = 15.0

    def centre():
        world = calm_world(scenario)
        v = world.vehicles[0]
        nav = Recorder(v.autopilot)
        assert v.autopilot.set_mode(int(Mode.RTL))[0] == ACCEPTED
        world.run_for(70.0)
        log = world.truth_log(0)
        late = log.t_s > 40.0
        rows = nav.array()
        est = rows[:, 0] > 40.0
        return fit_circle(log.x_m[late], log.y_m[late]), fit_circle(rows[est, 1], rows[est, 2])

    (cx0, cy0, r0), _ = centre()
    sample = Gps.sample

    def biased(self, t):
        fix = sample(self, t)
        return fix._replace(x=fix.x + bias)

    monkeypatch.setattr(Gps, "sample", biased)
    (cx1, cy1, r1), (ex, ey, _) = centre()
    assert math.hypot(cx0 - X0, cy0 - Y0) < 0.5  # unbiased: the truth circles home
    assert math.hypot(ex - X0, ey - Y0) < 0.5  # biased: the estimate still circles home
    assert cx1 - cx0 == pytest.approx(-bias, abs=0.5)
    assert cy1 - cy0 == pytest.approx(0.0, abs=0.5)
    assert r1 == pytest.approx(r0, abs=0.3)
