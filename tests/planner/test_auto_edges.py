"""target_edge = "auto": the planner gives each such aircraft the edge that makes the longest
seed shortest (then the sum), over the free edges."""

import math

import numpy as np

from factories import craft, open_scenario
from planner.plan import _bottleneck_assignment, plan_heuristic
from salvo.scenario import parse_scenario

SQUARE = [[-6, -6], [6, -6], [6, 6], [-6, 6]]  # edges 0 S, 1 E, 2 N, 3 W


def _scenario(aircraft):
    return parse_scenario(open_scenario(target=SQUARE, aircraft=aircraft, v=(3.0, 9.0),
                                        domain=[[-200, -200], [200, -200], [200, 200],
                                                [-200, 200]]))


def test_each_aircraft_gets_the_edge_facing_it():
    sc = _scenario([craft("A1", (-150, 0), 0, "auto", speed=9.0),
                    craft("A2", (150, 10), 180, "auto", speed=9.0, altitude=40)])
    plan = plan_heuristic(sc)
    edges = {ap.aircraft.id: ap.aircraft.target_edge for ap in plan.aircraft}
    assert edges == {"A1": 3, "A2": 1}
    assert plan.scenario.aircraft[0].arrival_point_m == (-6.0, 0.0)
    assert math.cos(plan.aircraft[1].aircraft.final_heading_rad - math.pi) > 1 - 1e-12


def test_fixed_edges_stay_and_are_not_offered():
    sc = _scenario([craft("A1", (-150, 0), 0, 3, speed=9.0),
                    craft("A2", (-150, 30), 0, "auto", speed=9.0, altitude=40)])
    plan = plan_heuristic(sc)
    a1, a2 = (ap.aircraft for ap in plan.aircraft)
    assert a1.target_edge == 3 and not a1.edge_auto
    assert a2.target_edge == 2  # from the north-west: the north edge beats the south one


def test_bottleneck_before_sum():
    # the sum prefers the diagonal (0 + 10) but its longest seed is 10; the other way 6 and 6
    assert _bottleneck_assignment(np.array([[0.0, 6.0], [6.0, 10.0]])) == [1, 0]
    # a row's only allowed column wins even when it is expensive
    assert _bottleneck_assignment(np.array([[1.0, 2.0], [math.inf, 50.0]])) == [0, 1]
