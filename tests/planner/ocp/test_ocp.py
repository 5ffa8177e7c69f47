"""Known answers of the optimal-control stage (hand-built corridors; paper_strike end to end)."""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
import pytest
import shapely
from helpers import LIMITS, aircraft, l_corridor, line, seed_of, strip
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.ocp.check import POSITION_TOL_M, check
from planner.ocp.collocation import solve_transit
from planner.ocp.orbit_nlp import shortest_flight_m, solve_orbit
from planner.ocp.problem import (
    ARRIVAL_SPAN,
    OrbitProblem,
    State,
    to_barycentric,
    to_cartesian,
    transit_problem,
)
from planner.ocp.transit import transit_leg

V = LIMITS.v_max_m_s
R = LIMITS.min_turn_radius_m


def _strip_problem(length=100.0):
    mesh, corridor = strip(length)
    ac = aircraft((0.0, 10.0), 0.0, ((length, 0.0), (length, 20.0)), 0.0)
    return transit_problem(ac, corridor, seed_of([line((0.0, 10.0), 0.0, length)]), LIMITS,
                           mesh=mesh)


def test_straight_corridor_min_time_is_length_over_vmax():
    sol = solve_transit(_strip_problem())
    assert sol.ok
    assert sol.duration_s == pytest.approx(100.0 / V, abs=1e-5)


@pytest.mark.parametrize("turns, slow", [(1, 1.0), (2, 1.0), (1, 1.6)])
def test_orbit_with_slack_of_whole_fast_circles_flies_vmax(turns, slow):
    time_s = turns * 2 * math.pi * R / V * slow
    pb = OrbitProblem("O", (0.0, R), R, 1, turns, time_s, State(0.0, 0.0, 0.0, V / R, V), LIMITS)
    sol = solve_orbit(pb)
    report, _ = check(sol, LIMITS)
    assert sol.ok and report.ok
    assert sol.heading_rad[-1] == pytest.approx(2 * math.pi * turns)
    if slow == 1.0:
        np.testing.assert_allclose(sol.speed_m_s, V, atol=1e-6)
    else:
        assert sol.speed_m_s.min() < V - 1.0  # the slower circle of the paper's aircraft 3


@pytest.mark.parametrize("turns", [1, 2])
def test_circles_shorter_than_the_least_flyable_distance_do_not_solve(turns):
    """shortest_flight_m is a sound skip: across orbit times from the slowest flyable to
    v_max's, a count whose circles are shorter than it never solves, and ones that clear it
    comfortably do (both sides occur)."""
    from planner.ocp.coordinate import SHORT_MARGIN_M

    circle = 2 * math.pi * R * turns
    sides = set()
    for time_s in np.linspace(circle / V, 1.6 * circle / LIMITS.v_min_m_s, 9):
        pb = OrbitProblem("O", (0.0, R), R, 1, turns, float(time_s),
                          State(0.0, 0.0, 0.0, V / R, V), LIMITS)
        least = shortest_flight_m(pb)
        if circle < least - SHORT_MARGIN_M:
            assert not solve_orbit(pb).ok, f"{time_s:.1f} s: solved below {least:.1f} m"
            sides.add("short")
        elif circle > least + 5.0:
            assert solve_orbit(pb).ok
            sides.add("long")
    assert sides == {"short", "long"}


def test_no_least_distance_where_the_speeds_cannot_be_flown():
    fast = OrbitProblem("O", (0.0, R), R, 1, 1, 10.0, State(0.0, 0.0, 0.0, 0.0, 2 * V), LIMITS)
    brief = OrbitProblem("O", (0.0, R), R, 1, 1, 0.01, State(0.0, 0.0, 0.0, 0.0, V), LIMITS,
                         exit_speed_m_s=LIMITS.v_min_m_s)
    assert shortest_flight_m(fast) is None and shortest_flight_m(brief) is None


tri_strategy = st.lists(st.floats(-50, 50), min_size=6, max_size=6).map(
    lambda v: np.array(v).reshape(3, 2)).filter(
    lambda t: abs((t[1, 0] - t[0, 0]) * (t[2, 1] - t[0, 1])
                  - (t[1, 1] - t[0, 1]) * (t[2, 0] - t[0, 0])) > 1.0)


@settings(max_examples=50, deadline=None)
@given(tri_strategy, st.floats(-1, 2), st.floats(-1, 2))
def test_barycentric_cartesian_round_trip(tri, a, b):
    p = np.array([a, b]) * 10.0
    lam = to_barycentric(tri, p)
    assert lam.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(to_cartesian(tri, lam), p, atol=1e-7)


def test_l_corridor_phase_continuity_and_accuracy():
    mesh, corridor, ac, seed = l_corridor()
    pb = transit_problem(ac, corridor, seed, LIMITS, mesh=mesh)
    leg = transit_leg(pb, keepouts=None)
    assert leg.ok, leg.message()
    sol = leg.solution
    assert sol.duration_s < seed.time_s + 5.0
    for k, (o0, o1) in enumerate(pb.portal_opposite):
        end = np.flatnonzero(sol.phase == k)[-1]
        start = end + 1
        assert sol.phase[start] == k + 1
        assert sol.alpha[end, o0] == pytest.approx(0.0, abs=1e-8)
        assert sol.alpha[start, o1] == pytest.approx(0.0, abs=1e-8)
        for arr in (sol.x_m, sol.y_m, sol.heading_rad, sol.heading_rate_rad_s, sol.speed_m_s,
                    sol.t_s):
            assert arr[end] == pytest.approx(arr[start], abs=1e-7)
    assert sol.heading_rad[-1] == pytest.approx(math.pi / 2)
    assert leg.report.position_error_m <= POSITION_TOL_M
    assert np.all(sol.alpha >= -1e-8)


def test_fixed_time_transit_meets_its_time_exactly():
    pb = _strip_problem()
    fast = solve_transit(pb)
    leg = transit_leg(pb, keepouts=None, transit_time_s=fast.duration_s + 2.0, warm=fast)
    assert leg.ok, leg.message()
    assert leg.solution.duration_s == pytest.approx(fast.duration_s + 2.0, abs=1e-6)


def test_impossible_final_heading_is_infeasible_not_success():
    mesh, corridor = strip(30.0, 4.0, cells=1)
    ac = aircraft((0.0, 2.0), 0.0, ((30.0, 0.0), (30.0, 4.0)), 0.0)
    pb = transit_problem(ac, corridor, seed_of([line((0.0, 2.0), 0.0, 30.0)]), LIMITS)
    # a 90° turn needs ≥ 6 s at γ_max and far more than 4 m of width
    pb = type(pb)(**{**pb.__dict__, "final_heading_rad": math.pi / 2})
    leg = transit_leg(pb, keepouts=None)
    assert not leg.ok
    assert leg.status in ("infeasible", "max_iterations", "failed", "check_failed")
    assert "S: transit (2 phases)" in leg.message()


def test_fixed_time_transit_with_slack_cruises_at_its_mean_speed():
    """Slack in a fixed-time transit is spread as a steady cruise, not run down towards v_min
    at the end (that aircraft would have no speed in hand there against a tailwind)."""
    pb = _strip_problem(300.0)
    fast = solve_transit(pb)
    total = 1.3 * fast.duration_s
    sol = solve_transit(pb, transit_time_s=total, warm=fast)
    assert sol.ok
    later = sol.speed_m_s[sol.t_s > 0.5 * total]
    # measured: 6.85-6.86 m/s at a mean of 7.03 m/s; the effort cost alone runs it down
    # from 6.76 to 5.98 m/s
    assert later.max() - later.min() < 0.2
    assert later.min() > 300.0 / total - 0.4


def test_arrival_point_stays_on_the_middle_of_its_edge():
    """From a start near the strip's wall, the straight minimum-time path would cross the
    target edge 2 m from its corner; the arrival is held inside ARRIVAL_SPAN of the edge."""
    mesh, corridor = strip(100.0)
    ac = aircraft((0.0, 2.0), 0.0, ((100.0, 0.0), (100.0, 20.0)), 0.0)
    pb = transit_problem(ac, corridor, seed_of([line((0.0, 2.0), 0.0, 100.0)]), LIMITS,
                         mesh=mesh)
    sol = solve_transit(pb)
    assert sol.ok
    lo, hi = ARRIVAL_SPAN
    assert sol.x_m[-1] == pytest.approx(100.0, abs=1e-6)
    assert 20.0 * lo - 1e-6 <= sol.y_m[-1] <= 20.0 * hi + 1e-6


def test_a_reintegrated_end_past_the_gate_by_its_own_error_stays_inside_the_corridor():
    """The collocated end lies on the gate edge (the corridor's boundary); its re-integration
    may land past it by the interval error the check already judges. That must not count as
    leaving the corridor (it doubled every phase's intervals three times on a 10-aircraft
    city), while a path that leaves the corridor before the end still does."""
    problem = _strip_problem()
    sol = solve_transit(problem)
    polygon = problem.corridor.polygon
    last = sol.interval_starts[-1]
    x = sol.x_m.copy()
    x[last] += 0.005  # the last interval re-integrates from 5 mm further on
    past = dataclasses.replace(sol, x_m=x)
    report, dense = check(past, LIMITS, corridor=polygon)
    assert dense.x_m[-1] > 100.0 + 0.004  # the dense end is past the gate
    assert report.position_error_m < POSITION_TOL_M
    assert report.inside_corridor and report.ok
    middle = sol.interval_starts[len(sol.interval_starts) // 2]
    narrow = polygon.difference(shapely.box(40.0, 9.999, 60.0, 10.02))
    assert narrow.distance(shapely.Point(sol.x_m[middle], sol.y_m[middle])) > 0.0
    report, _ = check(sol, LIMITS, corridor=narrow)  # a 21 mm notch under the middle
    assert report.position_error_m < POSITION_TOL_M
    assert not report.inside_corridor and not report.ok


@pytest.mark.parametrize("source, first_ok, side_by_side", [
    ("seed", False, True), ("seed", True, True), ("tracked", False, False)])
def test_a_doubtful_straight_arrival_and_its_gate_free_retry_run_side_by_side(
        monkeypatch, source, first_ok, side_by_side):
    """From an untracked guess the straight arrival and the gate-free retry are solved in two
    worker processes at once; the leg is the one solving them in turn gives (the straight
    one where it solved, else the retry after the straight one's attempts). From a tracked
    guess the retry waits for the straight arrival's failure, here."""
    from planner.ocp import transit

    monkeypatch.setenv("SALVO_WORKERS", "2")

    def solve(problem, **kwargs):
        ok = first_ok if problem.straight_arrival else True
        tried = transit.Attempt(f"{problem.straight_arrival}@{os.getpid()}",
                                "ok" if ok else "infeasible", "", 1, 0.0)
        return transit.Leg("transit", "A", 1, tried.status, None, None, None, (tried,))

    monkeypatch.setattr(transit, "_transit_leg", solve)
    base = _strip_problem()
    problem = dataclasses.replace(base, guess=dataclasses.replace(base.guess, source=source))
    leg = transit.transit_leg(problem, keepouts=None)
    labels = [a.label.split("@") for a in leg.attempts]
    assert [arrival for arrival, _ in labels] == (["True"] if first_ok else ["True", "False"])
    assert leg.ok
    pids = {int(pid) for _, pid in labels}
    assert (os.getpid() not in pids) == side_by_side
