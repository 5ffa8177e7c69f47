"""Property tests on random maps: whatever the planner returns is flyable and simultaneous."""

import math

from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point

from factories import craft, open_scenario
from planner.plan import plan_heuristic
from salvo.errors import ScenarioError
from salvo.scenario import parse_scenario

TARGET = [[150, 165], [135, 140], [165, 140]]  # edges 0 (NW), 1 (S), 2 (NE)
STARTS = [((-60, -60), 0), ((-60, 250), 0), ((260, -60), 90)]


@st.composite
def maps(draw):
    n = draw(st.integers(0, 8))
    boxes = []
    for _ in range(n):
        x = draw(st.floats(-80, 260))
        y = draw(st.floats(-80, 260))
        w = draw(st.floats(5, 50))
        h = draw(st.floats(5, 50))
        box = [[x, y], [x + w, y], [x + w, y + h], [x, y + h]]
        from shapely.geometry import Polygon

        poly = Polygon(box).buffer(3.0)
        if poly.distance(Polygon(TARGET)) < 25 or any(
                poly.distance(Point(s)) < 30 for s, _ in STARTS):
            continue
        boxes.append(box)
    count = draw(st.integers(1, 3))
    edges = draw(st.permutations([0, 1, 2]))[:count]
    aircraft = [craft(f"A{i + 1}", STARTS[i][0], STARTS[i][1], e, altitude=30 + 10 * i)
                for i, e in enumerate(edges)]
    return open_scenario(target=TARGET, keepouts=boxes, aircraft=aircraft, offset=3.0)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(maps())
def test_plans_on_random_maps_are_flyable_and_simultaneous(table):
    try:
        sc = parse_scenario(table)
        plan = plan_heuristic(sc)
    except ScenarioError as exc:
        assume("corridor" not in str(exc) and "no path" not in str(exc))  # honest answers
        raise
    _assert_flyable_and_simultaneous(sc, plan)


def _assert_flyable_and_simultaneous(sc, plan):
    r = sc.limits.min_turn_radius_m
    arrival = plan.arrival_time_s
    for ap in plan.aircraft:
        a, seed, slot = ap.aircraft, ap.seed, ap.slot
        poses, _ = seed.sample()
        line = LineString(poses[:, :2])
        assert not line.intersects(sc.keepout_union), a.id
        assert sc.domain.covers(line)
        assert all(abs(g.curvature_1_m) <= 1 / r + 1e-12 for g in seed.segments)
        x, y, h = seed.segments[-1].end_pose
        assert math.dist((x, y), a.arrival_point_m) < 1e-6
        assert math.cos(h - a.final_heading_rad) > 1 - 1e-9
        assert abs(slot.orbit.time_s + slot.transit_time_s - arrival) < 1e-9
        assert slot.status in ("ok", "slow_transit")
        if slot.orbit.count:
            disk = Point(slot.orbit.center_m).buffer(slot.orbit.radius_m * (1 - 1e-9))
            assert sc.domain.contains(disk) and not disk.intersects(sc.keepout_union)
        traj = ap.trajectory
        assert abs(traj.t_s[-1] - arrival) < 1e-9
        assert (traj.speed_m_s >= sc.limits.v_min_m_s - 1e-9).all()
        assert (abs(traj.heading_rate_rad_s) <= sc.limits.heading_rate_max_rad_s + 1e-9).all()


def test_two_overlapping_keepouts_at_the_origin_plan():
    """The random-maps draw that found a mesh bug (CI at 3717256): two overlapping boxes at
    (0, 0) whose offset union has corners 4e-16 m apart."""
    table = open_scenario(target=TARGET,
                          keepouts=[[[0.0, 0.0], [5.0, 0.0], [5.0, 5.0], [0.0, 5.0]],
                                    [[0.0, 0.0], [42.95800380735706, 0.0],
                                     [42.95800380735706, 5.0], [0.0, 5.0]]],
                          aircraft=[craft("A1", STARTS[0][0], 0, 0, altitude=30),
                                    craft("A2", STARTS[1][0], 0, 1, altitude=40)], offset=3.0)
    sc = parse_scenario(table)
    _assert_flyable_and_simultaneous(sc, plan_heuristic(sc))
