"""Curvature-constrained search: flyable paths where the corridor seed has none or detours,
and an honest 'no path' that names every aircraft and where it is stuck."""

import contextlib
import math

import numpy as np
import pytest
from shapely.geometry import LineString, box

from factories import craft, open_scenario
from planner.dubins_words import dubins_paths
from planner.mesh import triangulate
from planner.plan import _flyable_seed, plan_heuristic
from planner.search import find_path, free_grid
from salvo.errors import ScenarioError
from salvo.scenario import parse_scenario

R = 9.0 / math.radians(45.0)  # the small-UAS turn radius, 11.46 m
SQUARE = [[-6, -6], [6, -6], [6, 6], [-6, 6]]  # edges 0 S, 1 E, 2 N, 3 W
# two blocks forming a street 10 m between footprints (4 m free after the 3 m offset), the
# only way east; the target sits beyond its east end
STREET = [[[40, 5], [140, 5], [140, 150], [40, 150]],
          [[40, -150], [140, -150], [140, -5], [40, -5]]]
# a court 14 m wide (free), closed at its north end, open to the south
COURT = [[[-30, -10], [-10, -10], [-10, 60], [-30, 60]],
         [[10, -10], [30, -10], [30, 60], [10, 60]],
         [[-30, 60], [30, 60], [30, 80], [-30, 80]]]


def _scenario(keepouts, starts, target=SQUARE, domain=None):
    aircraft = [craft(f"A{i + 1}", s, h, e, speed=9.0, altitude=30 + 10 * i)
                for i, (s, h, e) in enumerate(starts)]
    return parse_scenario(open_scenario(
        target=target, keepouts=keepouts, aircraft=aircraft, offset=3.0, v=(3.0, 9.0),
        domain=domain or [[-150, -150], [150, -150], [150, 150], [-150, 150]]),
        path="city.toml")


def _search(sc, a):
    mesh = triangulate(sc)
    grid = free_grid(mesh.free_space, sc.keepout_union)
    return find_path(grid, a.id, (*a.start_m, a.start_heading_rad),
                     (*a.arrival_point_m, a.final_heading_rad), radius_m=R, v_max_m_s=9.0)


def _corridor_seed(sc, a):
    mesh = triangulate(sc)
    goals = {b.id: mesh.locate(b.arrival_point_m, b.final_heading_rad + math.pi)
             for b in sc.aircraft}
    return _flyable_seed(sc, mesh, a, goals, lambda stage: contextlib.nullcontext())


def _assert_flyable(sc, a, seed, radius_m=R):
    """Checked from densely sampled positions only: clear of the offset keep-outs and the
    target, in the domain, curvature ≤ 1/R (three-point circles), start and end poses."""
    poses, s = seed.sample(0.1)
    xy = poses[:, :2]
    line = LineString(xy)
    assert not line.intersects(sc.keepout_union)
    assert sc.domain.covers(line)
    assert line.intersection(sc.target).length < 1e-6
    a_, b_, c_ = xy[:-2], xy[1:-1], xy[2:]
    area2 = np.abs((b_[:, 0] - a_[:, 0]) * (c_[:, 1] - a_[:, 1])
                   - (c_[:, 0] - a_[:, 0]) * (b_[:, 1] - a_[:, 1]))
    sides = (np.linalg.norm(b_ - a_, axis=1) * np.linalg.norm(c_ - b_, axis=1)
             * np.linalg.norm(c_ - a_, axis=1))
    keep = sides > 1e-9
    assert (2 * area2[keep] / sides[keep]).max() <= 1 / radius_m * 1.001
    assert np.linalg.norm(xy[0] - a.start_m) < 1e-9
    assert math.cos(poses[0, 2] - a.start_heading_rad) > 1 - 1e-9
    assert np.linalg.norm(xy[-1] - a.arrival_point_m) < 1e-6
    assert math.cos(poses[-1, 2] - a.final_heading_rad) > 1 - 1e-9
    assert seed.length_m == pytest.approx(s[-1], abs=1e-6)
    # the last turn radius before the target edge is flown straight
    end = LineString(xy[s >= s[-1] - radius_m + 1e-6])
    assert abs(end.length - LineString([end.coords[0], end.coords[-1]]).length) < 1e-6


def test_hook_turn_under_the_target_where_the_corridor_has_none():
    # four aircraft from the west; A1's gate (south edge) is reached only round the target,
    # under it, and the corridor search bars the others' gate triangles on the way
    sc = _scenario([], [((-120, 40), 0, 0), ((-120, 0), 0, 1), ((-120, -40), 0, 2),
                        ((-120, 80), 0, 3)])
    a = sc.aircraft[0]
    assert "no corridor" in _corridor_seed(sc, a)
    found = _search(sc, a)
    assert found.seed is not None
    _assert_flyable(sc, a, found.seed)
    poses, _ = found.seed.sample(0.5)
    assert poses[:, 1].min() < -6 - R  # under the target, then up onto its south edge
    assert found.seed.length_m < 1.2 * 160.0
    plan = plan_heuristic(sc)
    assert plan.aircraft[0].seed.segments == found.seed.segments


def test_straight_run_down_a_street_narrower_than_two_radii():
    sc = _scenario(STREET, [((-60, 20), 300, 3)], target=[[170, -6], [182, -6], [182, 6],
                                                          [170, 6]],
                   domain=[[-100, -150], [300, -150], [300, 150], [-100, 150]])
    a = sc.aircraft[0]
    found = _search(sc, a)
    assert found.seed is not None
    _assert_flyable(sc, a, found.seed)
    poses, _ = found.seed.sample(0.1)
    inside = (poses[:, 0] > 40) & (poses[:, 0] < 140)
    assert inside.any()
    assert np.abs(poses[inside, 1]).max() < 2.0  # in the 4 m of free street
    assert np.ptp(poses[inside, 2]) < 1e-9  # no turn inside it: one straight line
    assert abs(math.sin(poses[inside, 2][0])) < 0.05


def test_straight_run_through_a_slot_where_the_corridor_seed_has_none():
    from test_corridor import narrow_slot_scenario

    sc = narrow_slot_scenario()
    a = sc.aircraft[0]
    r = sc.limits.min_turn_radius_m
    assert "too tight" in _corridor_seed(sc, a)
    plan = plan_heuristic(sc)
    seed = plan.aircraft[0].seed
    assert seed.turn_radius_m == r
    poses, _ = seed.sample(0.1)
    inside = (poses[:, 1] > 40) & (poses[:, 1] < 60)
    assert inside.any() and np.abs(poses[inside, 0] - 60).max() < 2.0  # in the 4 m slot
    _assert_flyable(sc, a, seed, r)


def test_shorter_search_path_replaces_a_detouring_corridor_seed():
    sc = _scenario([], [((-120, 40), 0, 0), ((-120, -40), 0, 3)])
    a = sc.aircraft[0]
    corridor = _corridor_seed(sc, a)
    found = _search(sc, a)
    assert found.seed.length_m < corridor.length_m / 1.15
    plan = plan_heuristic(sc)
    assert plan.aircraft[0].seed.segments == found.seed.segments
    assert [ap.seed.source for ap in plan.aircraft] == ["search", "corridor"]
    _assert_flyable(sc, a, plan.aircraft[0].seed)
    assert plan.aircraft[1].seed.length_m == _corridor_seed(sc, sc.aircraft[1]).length_m


def test_dead_end_court_is_no_path_naming_the_aircraft_and_the_pocket():
    sc = _scenario(COURT, [((0, 20), 90, 0)], target=[[80, -60], [92, -60], [92, -48],
                                                      [80, -48]])
    found = _search(sc, sc.aircraft[0])
    assert found.seed is None
    assert found.why == f"no path of turn radius {R:.2f} m leaves the pocket at (0, 20)"
    assert box(-7, -10, 7, 57).contains(box(*found.stuck_m, *found.stuck_m))
    with pytest.raises(ScenarioError, match=r"^city.toml: aircraft\[0\]: A1: no path of turn "
                                            r"radius 11.46 m leaves the pocket at \(0, 20\)$"):
        plan_heuristic(sc)


def test_every_aircraft_without_a_path_is_named_in_one_error():
    court2 = [[[x + 100, y] for x, y in k] for k in COURT]
    sc = _scenario(COURT + court2, [((0, 20), 90, 0), ((-100, -100), 0, 1),
                                    ((100, 30), 90, 2)],
                   target=[[40, -100], [52, -100], [52, -88], [40, -88]])
    with pytest.raises(ScenarioError) as info:
        plan_heuristic(sc)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("city.toml: aircraft[0], aircraft[2]: A1: no path of turn radius "
                              "11.46 m leaves the pocket at (0, 20); A3: no path of turn "
                              "radius 11.46 m leaves the pocket at (100, 30)")
    assert "A2" not in message


def test_search_is_deterministic():
    sc = _scenario([], [((-120, 40), 0, 0), ((-120, -40), 0, 3)])
    a = sc.aircraft[0]
    first, second = _search(sc, a), _search(sc, a)
    assert first.seed.segments == second.seed.segments
    assert first.expansions == second.expansions


def test_dubins_words_reach_their_goal_and_match_closed_forms():
    rng = np.random.default_rng(3)
    for _ in range(200):
        start = (*rng.uniform(-40, 40, 2), rng.uniform(-7, 7))
        goal = (*rng.uniform(-40, 40, 2), rng.uniform(-7, 7))
        words = dubins_paths(start, goal, R)
        assert words  # a Dubins path always exists
        for length, segs in words:
            x, y, h = segs[-1].end_pose
            assert math.hypot(x - goal[0], y - goal[1]) < 1e-6
            assert math.cos(h - goal[2]) > 1 - 1e-9
            assert length == pytest.approx(sum(g.length_m for g in segs))
        assert [w[0] for w in words] == sorted(w[0] for w in words)
    assert dubins_paths((0, 0, 0), (50, 0, 0), R)[0][0] == pytest.approx(50.0)
    # a U-turn onto the parallel track 2R to the left: half a circle
    assert dubins_paths((0, 0, 0), (0, 2 * R, math.pi), R)[0][0] == pytest.approx(math.pi * R)


@pytest.mark.parametrize("turn", [1, -1])
def test_path_can_start_turning_a_given_way(turn):
    # an aircraft leaving an orbit still turns its way: the path's first arc follows it
    sc = _scenario([], [((-120, 40), 0, 0), ((-120, -40), 0, 3)])
    a = sc.aircraft[0]
    mesh = triangulate(sc)
    grid = free_grid(mesh.free_space, sc.keepout_union)
    found = find_path(grid, a.id, (*a.start_m, a.start_heading_rad),
                      (*a.arrival_point_m, a.final_heading_rad), radius_m=R, v_max_m_s=9.0,
                      first_turn=turn)
    assert found.seed.segments[0].curvature_1_m * turn > 0
    _assert_flyable(sc, a, found.seed)


def test_boxed_in_final_approach_is_no_path_naming_the_approach():
    # a wall 16 m below the target's south edge (13 m of free space after the offset): the
    # approach pose 11.46 m below the edge cannot be reached on a turn of radius 11.46 m
    wall = [[[-60, -55], [60, -55], [60, -16], [-60, -16]]]
    sc = _scenario(wall, [((0, 60), 90, 0)], target=[[-6, 0], [6, 0], [6, 12], [-6, 12]])
    found = _search(sc, sc.aircraft[0])
    assert found.seed is None
    assert found.why == (f"no path of turn radius {R:.2f} m enters the final approach to its "
                         f"target edge at (0, -11)")
    assert found.stuck_m == pytest.approx((0.0, -R))


def test_raster_by_scanlines_is_contains_xy_point_by_point():
    """The free-space raster fills scanlines; it must equal the point-by-point test, also
    where a row of centres runs through polygon vertices and along horizontal edges (there
    only centres lying on the boundary itself may differ)."""
    import shapely
    from shapely.geometry import Polygon, box

    from planner.search import _centres_inside

    rng = np.random.default_rng(3)
    holes = [box(x, y, x + w, y + h) for x, y, w, h in rng.uniform(5, 60, (12, 4))]
    poly = box(0, 0, 100, 80).difference(shapely.union_all(holes)).union(
        Polygon([(100, 0), (130, 40), (100, 80)]))
    cell = 0.5
    for off in (-1.0, -1.25):  # -1.25: rows of centres at y = 0, 40, 80 (vertices, edges)
        xs = off + (np.arange(280) + 0.5) * cell
        ys = off + (np.arange(180) + 0.5) * cell
        xx, yy = np.meshgrid(xs, ys)
        want = shapely.contains_xy(poly, xx.ravel(), yy.ravel()).reshape(xx.shape)
        assert 0 < want.sum() < want.size
        got = _centres_inside(poly, xs, ys)
        r, c = np.nonzero(got != want)
        assert (shapely.distance(poly.boundary, shapely.points(xs[c], ys[r])) < 1e-12).all()
        assert len(r) <= (off == -1.25) * 300  # none where no centre is on the boundary
