"""Dubins seed: closed-form cases, continuity, curvature bound, clearance."""

import math

import numpy as np
import pytest

from factories import craft, open_scenario
from planner.plan import plan_heuristic
from salvo.scenario import parse_scenario

D = 150.0


def _u_turn_scenario(start_x, target_x):
    """Start heading north at (start_x, 10); arrive heading south at (target_x, 0)."""
    tgt = [[target_x - 1, 0], [target_x + 1, 0], [target_x, -2]]
    return parse_scenario(open_scenario(target=tgt, aircraft=[craft("A1", (start_x, 10), 90,
                                                                    0)]))


@pytest.mark.parametrize("start_x, target_x", [(0.0, D), (D, 0.0)], ids=["RSR", "LSL"])
def test_seed_length_equals_closed_form(start_x, target_x):
    sc = _u_turn_scenario(start_x, target_x)
    seed = plan_heuristic(sc).aircraft[0].seed
    r = sc.limits.min_turn_radius_m
    # half a turn on the two circles, the tangent between them, and the final straight of
    # one turn radius (the shortest approach the planner allows)
    expected = math.pi * r + math.hypot(D - 2 * r, r - 10.0) + r
    assert seed.length_m == pytest.approx(expected, abs=1e-6)
    turns = [np.sign(g.curvature_1_m) for g in seed.segments if g.kind == "arc"]
    assert turns == ([-1, -1] if start_x < target_x else [1, 1])
    assert seed.time_s == pytest.approx(expected / sc.limits.v_max_m_s)


def _check_seed_geometry(sc, ap):
    seed, a = ap.seed, ap.aircraft
    r = sc.limits.min_turn_radius_m
    x, y, h = (*a.start_m, a.start_heading_rad)
    for g in seed.segments:
        assert abs(g.curvature_1_m) <= 1 / r + 1e-12
        assert math.hypot(g.start_m[0] - x, g.start_m[1] - y) < 1e-6
        assert abs(g.start_heading_rad - h) < 1e-9
        x, y, h = g.end_pose
    assert math.dist((x, y), a.arrival_point_m) < 1e-6
    assert math.cos(h - a.final_heading_rad) > 1 - 1e-9
    assert seed.min_clearance_m > 0


def test_paper_strike_seeds(paper_scenario, paper_plan):
    for ap in paper_plan.aircraft:
        _check_seed_geometry(paper_scenario, ap)
    times = {ap.aircraft.id: ap.seed.time_s for ap in paper_plan.aircraft}
    # visibility estimates 44 / 28 / 22 s; Dubins seeds are somewhat longer
    assert 44.0 <= times["A1"] <= 48.0
    assert 28.0 <= times["A2"] <= 32.0
    assert 21.6 <= times["A3"] <= 25.0


def test_final_approach_is_straight_and_aligned(paper_plan):
    for ap in paper_plan.aircraft:
        last = ap.seed.segments[-1]
        assert last.kind == "line" and last.length_m >= ap.seed.turn_radius_m - 1e-9
        assert math.cos(last.start_heading_rad - ap.aircraft.final_heading_rad) > 1 - 1e-9


def test_corridor_contains_the_seed(paper_plan):
    from shapely.geometry import LineString

    for ap in paper_plan.aircraft:
        poses, _ = ap.seed.sample()
        line = LineString(poses[:, :2])
        assert ap.corridor.polygon.buffer(1e-6).covers(line), ap.aircraft.id
        # consecutive corridor triangles are mesh neighbours
        mesh = paper_plan.mesh
        for t0, t1 in zip(ap.corridor.triangles[:-1], ap.corridor.triangles[1:], strict=True):
            assert t1 in mesh.neighbors[t0]
