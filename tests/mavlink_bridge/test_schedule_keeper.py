"""The schedule keeper's pure core: projection, schedule error, airspeed with wind, limits,
and a closed loop with a kinematic vehicle (computed here) that it brings onto the schedule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavlink_bridge.holding import Holding, arc_schedule
from mavlink_bridge.schedule_keeper import Match, Schedule, ScheduleKeeper, transit_schedule

V = 20.0


def straight(v=V, length=2000.0):
    t = np.linspace(0.0, length / v, 201)
    return Schedule.of(t, v * t, np.zeros_like(t))


def keeper(sched, **kw):
    return ScheduleKeeper(sched, airspeed_min_m_s=10.0, airspeed_max_m_s=30.0, **kw)


def test_on_schedule_the_command_is_the_planned_speed():
    k = keeper(straight())
    out = k.update(5.0, 100.0, 0.0)
    assert out.error_m == pytest.approx(0.0, abs=1e-9)
    assert out.airspeed_m_s == pytest.approx(V)
    assert not out.saturated


@pytest.mark.parametrize("behind_m", [-10.0, 5.0, 10.0])
def test_error_is_the_along_track_lag_and_speeds_up_a_late_vehicle(behind_m):
    k = keeper(straight(), ki=0.0)
    out = k.update(5.0, 100.0 - behind_m, 3.0)
    assert out.error_m == pytest.approx(behind_m)
    assert out.error_s == pytest.approx(behind_m / V)
    assert out.crosstrack_m == pytest.approx(3.0)
    assert out.airspeed_m_s == pytest.approx(V + behind_m / k.tau_s)


def test_command_is_clamped_to_the_airspeed_limits():
    late = keeper(straight()).update(5.0, 0.0, 0.0)
    early = keeper(straight()).update(5.0, 160.0, 0.0)
    assert late.saturated and late.airspeed_m_s == 30.0
    assert early.saturated and early.airspeed_m_s == 10.0


def test_wind_converts_ground_speed_to_airspeed():
    head = keeper(straight()).update(5.0, 100.0, 0.0, wind_e_m_s=-5.0)
    cross = keeper(straight()).update(5.0, 100.0, 0.0, wind_n_m_s=3.0)
    assert head.airspeed_m_s == pytest.approx(V + 5.0)
    assert cross.airspeed_m_s == pytest.approx(math.hypot(V, 3.0))
    scaled = keeper(straight(), eas2tas=1.05).update(5.0, 100.0, 0.0)
    assert scaled.airspeed_m_s == pytest.approx(V / 1.05)


def test_projection_is_monotone_and_never_jumps_a_lap():
    h = Holding((0.0, 0.0), 60.0, True, (0.0, 60.0))
    sched = arc_schedule(h, 0.0, 60.0, 0.0, 2 * h.circumference_m / V, 2)
    assert sched.s_m[-1] == pytest.approx(2 * h.circumference_m, rel=1e-3)
    k = keeper(sched)
    last = 0.0
    for i in range(1, 80):  # two laps clockwise, 9 degrees a step
        a = math.pi / 2 - math.radians(9.0 * i)
        s = k.update(float(i), 61.0 * math.cos(a), 61.0 * math.sin(a)).s_m
        assert s >= last
        assert s == pytest.approx(60.0 * math.radians(9.0 * i), abs=1.0)
        last = s
    s_back = k.update(200.0, 61.0 * math.cos(a + 0.2), 61.0 * math.sin(a + 0.2)).s_m
    assert s_back == pytest.approx(last)  # a point behind the last match does not go back


def hairpin(v=9.0, gap_m=8.0):
    """East 100 m along y = 0, a half circle, west 100 m along y = gap_m, at v [m/s]."""
    r = gap_m / 2
    a = np.linspace(-math.pi / 2, math.pi / 2, 40)[1:]
    x = np.r_[np.linspace(0.0, 100.0, 101), 100.0 + r * np.cos(a),
              np.linspace(100.0, 0.0, 101)[1:]]
    y = np.r_[np.zeros(101), r + r * np.sin(a), np.full(100, gap_m)]
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]
    return Schedule.of(s / v, x, y)


def test_a_path_passing_close_to_itself_is_matched_on_the_pass_being_flown():
    """A hook turn's loop brings the path back within metres of itself (city corpus_10's
    A3). A vehicle on time but 4.5 m off its first pass, nearer the second, stays matched
    on the first (matched across the loop it was steered to the loop's end)."""
    sched = hairpin()
    k = keeper(sched)
    for i in range(19):  # 0.5 s ticks at 9 m/s along y = 4.5
        t = 0.5 * i
        out = k.update(t, 9.0 * t, 4.5)
        assert abs(out.error_m) < 0.5, (t, out)
    match = Match(sched, 150.0)  # as the stream mode's carrot searches
    for i in range(19):
        s, cross, _ = match(4.5 * i, 4.5)
        assert s == pytest.approx(4.5 * i, abs=0.5) and cross == pytest.approx(4.5)


@pytest.mark.parametrize("late_start_laps", [0.3, 0.8, 1.9])
def test_a_keeper_started_late_matches_the_lap_the_vehicle_is_on(late_start_laps):
    """The schedule starts where the vehicle was when it was made; the keeper's first tick
    comes later (the ground station busy: corpus_12's keepers, beside a simulator at 10x,
    started 3/4 of a holding lap late). A vehicle on schedule then is on time, not a lap
    late."""
    h = Holding((0.0, 0.0), 12.0, True, (0.0, 12.0))
    lap_s = h.circumference_m / V
    sched = arc_schedule(h, 0.0, 12.0, 0.0, 3 * lap_s, 3)
    k = keeper(sched, window_m=0.5 * h.circumference_m)  # as ground_timing sets it
    for i in range(40):  # on schedule from the late start on, 0.05 laps a tick
        t = (late_start_laps + 0.05 * i) * lap_s
        a = math.pi / 2 - 2.0 * math.pi * t / lap_s
        out = k.update(t, 12.0 * math.cos(a), 12.0 * math.sin(a))
        assert abs(out.error_m) < 0.5, (i, out)


def fly_kinematic(k: ScheduleKeeper, *, start_behind_m, eas2tas, wind_e=0.0, tau_v=2.0,
                  dt=0.02, t_end=80.0, period=0.5, velocity=True, errors=None):
    """A vehicle on the schedule's (eastward, straight) path whose true airspeed follows
    eas2tas × the command first-order (time constant tau_v), its ground velocity reported
    to the keeper when `velocity`; returns the keeper's last output (`errors`, a list:
    every tick's along-track error [m] appended)."""
    sched = k.schedule
    s = -start_behind_m
    tas = sched.v_at(0.0) - wind_e
    cmd = tas
    t, next_tick = 0.0, 0.0
    out = None
    while t < t_end:
        if t >= next_tick - 1e-9:
            sp = max(s, 0.0)
            x = float(np.interp(sp, sched.s_m, sched.x_m))
            y = float(np.interp(sp, sched.s_m, sched.y_m))
            out = k.update(t, x, y, wind_e_m_s=wind_e,
                           ground_m_s=(tas + wind_e, 0.0) if velocity else None)
            cmd = out.airspeed_m_s
            if errors is not None:
                errors.append(out.error_m)
            next_tick += period
        tas += (eas2tas * cmd - tas) / tau_v * dt
        s += (tas + wind_e) * dt  # the path runs east
        t += dt
    return out


@pytest.mark.parametrize("eas2tas,wind_e", [(1.0, 0.0), (1.06, 0.0), (1.06, -4.0)])
def test_closed_loop_brings_a_late_vehicle_onto_the_schedule(eas2tas, wind_e):
    out = fly_kinematic(keeper(straight()), start_behind_m=30.0, eas2tas=eas2tas,
                        wind_e=wind_e)
    assert abs(out.error_m) < 0.3, out


@pytest.mark.parametrize("wind_e,behind_m", [(0.0, 3.5), (1.5, 3.5), (0.0, 9.6)])
def test_a_late_release_is_caught_up_without_overshooting_on_a_lagging_airspeed(wind_e,
                                                                                 behind_m):
    """ArduPlane's airspeed follows its target about 4 s behind (TECS). A vehicle released
    3.5 m or 9.6 m late (city corpus_02, corpus_04) must come onto its schedule without
    being carried well early: in a tailwind near AIRSPEED_MIN it could not slow back.
    Without the ground velocity (no damping) the same loop overshoots."""
    sched = straight(v=7.5, length=600.0)

    def worst_early(velocity):
        errors = []
        k = ScheduleKeeper(sched, airspeed_min_m_s=5.0, airspeed_max_m_s=12.0, ki=0.01)
        fly_kinematic(k, start_behind_m=behind_m, eas2tas=1.0, wind_e=wind_e, tau_v=4.0,
                      period=1.0, t_end=60.0, velocity=velocity, errors=errors)
        assert abs(errors[-1]) < 0.3  # on schedule in the end
        return -min(errors)

    assert worst_early(True) < 0.15 * behind_m
    assert worst_early(False) > 0.4 * behind_m  # the loop this damping is for


def test_deterministic():
    a = fly_kinematic(keeper(straight()), start_behind_m=12.0, eas2tas=1.03)
    b = fly_kinematic(keeper(straight()), start_behind_m=12.0, eas2tas=1.03)
    assert a == b


def test_schedule_concatenation_and_transit_of_a_plan(plan):
    a = next(a for a in plan.aircraft if a.orbit.count > 0)
    tr = transit_schedule(a, 100.0)
    step = float(np.max(np.diff(a.trajectory.t_s)))
    assert 0.0 <= tr.t_s[0] - (100.0 + a.orbit.time_s) <= step
    assert tr.end_s == pytest.approx(100.0 + a.trajectory.t_s[-1])
    head = Schedule.of([0.0, tr.t_s[0]], [tr.x_m[0] - 50.0, tr.x_m[0]], [tr.y_m[0]] * 2)
    both = head.then(tr)
    assert both.s_at(tr.t_s[0]) == pytest.approx(50.0)
    assert both.end_s == tr.end_s
    with pytest.raises(ValueError):
        tr.then(head)
