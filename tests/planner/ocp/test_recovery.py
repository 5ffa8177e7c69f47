"""Optimal-stage recovery where a seed exists. The cases are drawn by bench/city_corpus.py
(seed 13: corpus_00, corpus_04, corpus_12, corpus_21, corpus_23 and corpus_24, copied as
generated); most
failed before with 'IPOPT Infeasible_Problem_Detected' (from straight flight, θ̇ = 0, the
seed's first turn is too wide under the γ limit for the buildings near the start; corpus_04
under `salvo check`'s conditions: phases that left out a triangle its guess crosses),
corpus_21 with its planned arrivals 9.2 s apart; city_07 is bench/city_cases.py's (seed 0)."""

import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point, Polygon

from factories import ROOT
from harness.check_cli import DEFAULT_MARGIN
from planner.ocp.coordinate import exit_speed
from planner.ocp.problem import transit_problem
from planner.ocp.transit import transit_leg
from planner.plan import _reseeding, plan, plan_heuristic
from salvo.scenario import parse_scenario


def _case(name, target, aircraft):
    return parse_scenario({
        "name": name, "units": "m", "building_offset": 3.0, "min_portal_width": 0.5,
        "origin": {"lat_deg": 60.1716, "lon_deg": 24.9445, "alt_m": 10.0},
        "domain": {"polygon": [[-350.0, -350.0], [350.0, -350.0], [350.0, 350.0],
                               [-350.0, 350.0]]},
        "limits": {"v_min": 3.0, "v_max": 9.0, "heading_rate_max_deg_s": 45.0,
                   "gamma_max_deg_s2": 10.0, "accel_max": 1.5},
        "target": {"polygon": target},
        "keepouts": {"geojson": "scenarios/data/helsinki-center-buildings.geojson"},
        "aircraft": [{"id": f"A{k + 1}", "start": s, "heading_deg": h, "speed": 9.0,
                      "altitude": 40.0 + 10 * k, "target_edge": e,
                      "final_heading_deg": "inward"} for k, (s, h, e) in enumerate(aircraft)],
    }, path=f"{name}.toml", base_dir=ROOT)


def corpus_00():
    return _case("corpus_00", [[-241.6, 215.41], [-258.89, 212.29], [-255.77, 195.0],
                               [-238.48, 198.12]],
                 [([-192.6, 73.2], 179.2, 0), ([-224.6, 346.6], 198.1, 2)])


def corpus_04():
    return _case("corpus_04", [[-21.6, -101.1], [-25.95, -117.77], [-9.34, -113.21]],
                 [([-30.3, 16.7], 89.8, 2), ([-56.4, 4.9], 228.7, 0)])


def corpus_12():
    return _case("corpus_12", [[23.94, 224.83], [13.44, 233.49], [4.78, 222.99],
                               [15.28, 214.33]],
                 [([163.5, 215.9], 291.4, 1), ([-98.7, 13.9], 149.5, 0),
                  ([-19.1, 42.0], 8.5, 3), ([246.9, 234.4], 178.1, 2)])


def corpus_21():
    return _case("corpus_21", [[6.7, -25.22], [5.8, -40.25], [19.27, -33.52]],
                 [([34.6, 197.5], 273.4, 0), ([-253.1, -145.1], 329.5, 1),
                  ([-102.2, 171.8], 314.9, 2)])


def city_07():
    """bench/city_cases.py's city_07 (seed 0), copied as generated."""
    return _case("city_07", [[-80.2, 199.6], [-64.2, 199.6], [-64.2, 215.6], [-80.2, 215.6]],
                 [([-77.8, -3.7], 170.1, 0), ([-19.0, -109.9], 264.3, 1),
                  ([-217.9, 310.4], 330.9, 2)])


def corpus_23():
    return _case("corpus_23", [[-31.61, 217.44], [-41.4, 212.45], [-36.42, 202.66],
                               [-26.63, 207.65]],
                 [([218.6, 243.4], 70.4, 1), ([-82.1, 11.4], 170.1, 2)])


def corpus_24():
    return _case("corpus_24", [[-112.55, 221.05], [-125.27, 225.35], [-129.57, 212.63],
                               [-116.85, 208.33]],
                 [([-85.0, -50.8], 205.4, 2), ([-309.1, 115.9], 322.0, 3)])


def test_lead_that_cannot_turn_from_straight_flight_holds_an_orbit():
    sc = corpus_00()
    heuristic = plan_heuristic(sc)
    a1 = heuristic.aircraft[0]
    assert heuristic.schedule.lead_id == "A1" and a1.slot.orbit.count == 0
    straight = transit_problem(a1.aircraft, a1.corridor, a1.seed, sc.limits,
                               mesh=heuristic.mesh)
    assert not transit_leg(straight, keepouts=sc.keepout_union).ok
    result = plan(sc)
    assert result.stage == "optimal" and result.status == "ok"
    held = result.aircraft[0]
    assert held.slot.orbit.count == 1
    assert held.slot.orbit.speed_m_s == pytest.approx(sc.limits.v_max_m_s)
    arrivals = [ap.trajectory.t_s[-1] for ap in result.aircraft]
    assert max(arrivals) - min(arrivals) < 1e-3
    for ap in result.aircraft:
        assert abs(ap.trajectory.heading_rate_rad_s).max() <= \
            sc.limits.heading_rate_max_rad_s + 1e-6


def test_reseeding_starts_on_the_orbit_side_then_tries_the_other_seed():
    sc = corpus_12()
    heuristic = plan_heuristic(sc)
    by_id = {ap.aircraft.id: ap for ap in heuristic.aircraft}
    # A3 can orbit only clockwise (3 m from a wall on its left) but its seed turns left first;
    # A4 already turns its orbit's way on a search path
    assert by_id["A3"].seed.source == "corridor" and by_id["A4"].seed.source == "search"
    choices = _reseeding(sc, heuristic, {"A3", "A4"})
    # then the search's path with wider turns, in WIDE_RADIUS_SCALES' order
    assert choices == {"A3": ["cw", "search", "wide", "wider"],
                       "A4": ["corridor", "wide", "wider"]}
    prefer = {i: c[0] for i, c in choices.items()}
    again = plan_heuristic(sc, prefer=prefer)
    a3 = next(ap for ap in again.aircraft if ap.aircraft.id == "A3")
    assert a3.seed.source == "search" and a3.seed.segments[0].curvature_1_m < 0
    a4 = next(ap for ap in again.aircraft if ap.aircraft.id == "A4")
    assert a4.seed.source == "corridor"
    assert math.isclose(a3.seed.turn_radius_m, sc.limits.min_turn_radius_m)


@pytest.mark.slow
def test_corpus_12_plans_after_recovery():
    result = plan(corpus_12())
    assert result.stage == "optimal" and result.status == "ok"


def test_held_aircraft_reschedules_without_its_dropped_straight_leg():
    """corpus_24 as `salvo check` plans it for the ArduPlane model (speeds ArduPlane holds,
    timing margin 0.3): an aircraft held on an orbit is re-solved in a later round; that
    crashed (KeyError) looking for the straight leg it had dropped. Now it plans."""
    sc = corpus_24().held_by_arduplane()
    result = plan(sc, margin=0.3)
    assert result.stage == "optimal" and result.status == "ok"
    arrivals = [ap.trajectory.t_s[-1] for ap in result.aircraft]
    assert max(arrivals) - min(arrivals) < 1e-3
    for ap in result.aircraft:  # each ends on its own edge
        end = Point(ap.trajectory.x_m[-1], ap.trajectory.y_m[-1])
        assert end.distance(LineString(ap.aircraft.edge_m)) < 0.05


def test_aircraft_whose_turning_start_leaves_no_time_to_orbit_flies_straight_and_slower():
    """corpus_21: A1's straight-start minimum time (29.7 s) leaves room for an orbit before the
    common arrival (46.2 s, after A2's and A3's held orbits), but from that orbit's turn its
    transit takes 38.9 s, which leaves none. The schedule flipped A1 between the two each round
    and kept an orbit with the slow transit: arrivals 9.2 s apart, the optimal stage failed.
    Now A1 stays on its straight start, burning its slack by a slower transit."""
    result = plan(corpus_21())
    assert result.stage == "optimal" and result.status == "ok"
    a1 = result.aircraft[0]
    assert a1.slot.orbit.count == 0
    traj = a1.trajectory
    assert abs(traj.heading_rate_rad_s[0]) < 1e-6  # leaves its start in straight flight
    arrivals = [ap.trajectory.t_s[-1] for ap in result.aircraft]
    assert max(arrivals) - min(arrivals) < 1e-3
    # no circle flown: the heading never winds a full lap away from the start's
    wound = np.unwrap(traj.heading_rad) - traj.heading_rad[0]
    assert np.abs(wound).max() < 2 * math.pi
    assert traj.speed_m_s.min() >= result.scenario.limits.v_min_m_s - 1e-6
    for ap in result.aircraft:
        end = Point(ap.trajectory.x_m[-1], ap.trajectory.y_m[-1])
        assert end.distance(LineString(ap.aircraft.edge_m)) < 0.05


def _orbit_exit_problem(sc, heuristic, index):
    """The transit problem of aircraft `index` from its orbit exit (as the optimal stage
    poses it) and that orbit."""
    ap = heuristic.aircraft[index]
    orbit = ap.slot.orbit
    v = exit_speed(ap.aircraft, orbit, heuristic.schedule.margin, sc.limits)
    rate = (1 if orbit.direction == "ccw" else -1) * v / orbit.radius_m
    return transit_problem(ap.aircraft, ap.corridor, ap.seed, sc.limits, mesh=heuristic.mesh,
                           start_heading_rate_rad_s=rate, start_speed_m_s=v), orbit


def _samples_in_their_phases(problem, buffer_m):
    g = problem.guess
    for k, tri in enumerate(problem.triangles_m):
        inside = (g.t_s >= g.breaks_s[k]) & (g.t_s <= g.breaks_s[k + 1])
        poly = Polygon(tri).buffer(buffer_m)
        assert all(poly.covers(Point(x, y)) for x, y in zip(g.x_m[inside], g.y_m[inside],
                                                             strict=True)), k


def test_orbit_exit_guess_along_an_edge_keeps_one_phase_per_triangle(paper_scenario):
    """paper_strike A2: from its orbit the seed runs along the edge two corridor triangles
    share and crosses it back and forth (0.2-0.3 m deep). Every crossing was a phase (31
    for 29), nearly empty, and its minimum-time transit took IPOPT 298 iterations for 24.
    Now no triangle is a phase twice, every guess sample stays within 0.5 m of its phase's
    triangle, and the transit solves."""
    heuristic = plan_heuristic(paper_scenario)
    problem, orbit = _orbit_exit_problem(paper_scenario, heuristic, 1)
    assert orbit.count >= 1 and problem.guess.source == "tracked"
    chain = [int(t) for t in problem.corridor.triangles]
    assert len(chain) == len(set(chain))
    _samples_in_their_phases(problem, 0.5)
    leg = transit_leg(problem, keepouts=paper_scenario.keepout_union)
    assert leg.ok, leg.message()


def test_orbit_exit_guess_keeps_to_its_phases_and_solves():
    """corpus_04 as `salvo check` plans it (the speeds ArduPlane holds, margin 0.3): A1 leaves
    its clockwise orbit still turning, on the seed's first arc, which pokes out of the
    heuristic corridor's first triangle into a neighbour and back. The tracked guess took the
    corridor's triangles as its phases from where it settled on the seed, so no phase held
    that excursion and every transit from the orbit was infeasible (the optimal stage failed).
    Now the phases are the triangles the guess crosses: every guess sample lies in its own
    phase's triangle, and the transit solves."""
    sc = corpus_04().held_by_arduplane()
    heuristic = plan_heuristic(sc, margin=DEFAULT_MARGIN)
    problem, orbit = _orbit_exit_problem(sc, heuristic, 0)
    assert orbit.count >= 1 and orbit.direction == "cw"
    assert problem.guess.source == "tracked"
    _samples_in_their_phases(problem, 0.5)  # the samples are 0.45 m apart at v_max
    leg = transit_leg(problem, keepouts=sc.keepout_union)
    assert leg.ok, leg.message()


def test_the_lead_solves_from_straight_flight_with_its_tracked_start_phases():
    """city_07: the tracked start of A2 (the lead) leaves a triangle and comes back within
    0.5 m. Merging that as a graze (as the seed's tail does) left its minimum-time transit
    from straight flight unsolved: it held an orbit first and the team arrived at 49.91 s
    instead of 45.5 s. The merge keeps to the seed's tail."""
    result = plan(city_07())
    assert result.stage == "optimal"
    lead = next(ap for ap in result.aircraft if ap.aircraft.id == "A2")
    assert lead.slot.orbit.count == 0
    assert result.arrival_time_s < 46.0


def test_seed_with_wider_turns_where_the_gamma_limit_cannot_follow_the_seed():
    """corpus_23 as `salvo check` plans it (the speeds ArduPlane holds, v ≥ 7.25 m/s, margin
    0.3): A2's corridor seed and the search's path both run a narrow street with S-turns of
    one turn radius; unwinding a full-rate turn under the γ limit takes 9 s there, and every
    transit from either seed was infeasible (the seed plan was flown). The search's path with
    turns 1.25 turn radii wide leaves room to blend them: the optimal stage solves."""
    sc = corpus_23().held_by_arduplane()
    result = plan(sc, margin=DEFAULT_MARGIN)
    assert result.stage == "optimal" and result.status == "ok"
    a2 = result.aircraft[1]
    assert a2.seed.source == "search"
    assert a2.seed.turn_radius_m > 1.2 * sc.limits.min_turn_radius_m
    lim = sc.limits
    arrivals = [ap.trajectory.t_s[-1] for ap in result.aircraft]
    assert max(arrivals) - min(arrivals) < 1e-3
    for ap in result.aircraft:
        tr = ap.trajectory
        assert tr.speed_m_s.min() >= lim.v_min_m_s - 1e-6
        assert abs(tr.heading_rate_rad_s).max() <= lim.heading_rate_max_rad_s + 1e-6
        assert abs(tr.gamma_rad_s2).max() <= lim.gamma_max_rad_s2 + 1e-6
        assert LineString(np.column_stack([tr.x_m, tr.y_m])).distance(sc.keepout_union) > 0
        end = Point(tr.x_m[-1], tr.y_m[-1])
        assert end.distance(LineString(ap.aircraft.edge_m)) < 0.05


def test_time_limit_bounds_the_optimal_stage_and_its_recovery_together(monkeypatch,
                                                                        paper_scenario):
    """Each optimal-stage run (stubbed: 4 s on a fake clock, always failing A1) gets what is
    left of the limit; once it is spent no re-seeded run starts, and the seed plan is kept."""
    import planner.ocp as ocp_package
    import planner.plan as plan_module
    from planner.ocp.coordinate import OptimalResult

    clock = [0.0]
    granted = []

    class FakeTime:
        @staticmethod
        def perf_counter():
            return clock[0]

    def optimize(heuristic, *, time_limit_s=None):
        granted.append(time_limit_s)
        clock[0] += 4.0
        return OptimalResult("infeasible", None, ["A1: transit (9 phases) infeasible"])

    monkeypatch.setattr(plan_module, "time", FakeTime)
    monkeypatch.setattr(ocp_package, "optimize", optimize)
    unbounded = plan(paper_scenario, fallback="seed")
    assert unbounded.stage == "seed" and len(granted) >= 3 and set(granted) == {None}, granted
    granted.clear()
    clock[0] = 0.0
    bounded = plan(paper_scenario, fallback="seed", time_limit_s=10.0)
    assert bounded.stage == "seed"
    assert granted == [10.0, 6.0, 2.0][:len(granted)] and len(granted) >= 2, granted
    assert clock[0] - 4.0 < 10.0  # the last run started before the limit was spent
