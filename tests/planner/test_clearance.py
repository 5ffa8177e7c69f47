"""Tracking margin: the plan keeps it from footprints where there is room, says so per
aircraft where there is not, and writes what it holds into plan.json."""

import json

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from factories import craft, open_scenario
from planner.clearance import clearances
from planner.plan import plan, plan_heuristic
from planner.planjson import dumps_plan
from salvo.scenario import FT, TRACKING_MARGIN_M, parse_scenario

# a long wall with its east end at (60, 100..110); the minimum-time path to a target beyond
# its east end rounds that corner (no building offset, so the margin is all the planner's)
WALL = [[[-100, 100], [60, 100], [60, 110], [-100, 110]]]


def _wall_scenario(margin_m):
    table = open_scenario(target=[[100, 190], [116, 190], [108, 204]], keepouts=WALL,
                          aircraft=[craft("A1", (-50, 0), 0, 0)], offset=0.0)
    table["tracking_margin"] = margin_m
    return parse_scenario(table, path="wall.toml")


def _closest_to_footprints_m(sc, ap) -> float:
    tr = ap.trajectory
    path = LineString(np.column_stack([tr.x_m, tr.y_m]))
    return float(path.distance(shapely.union_all(sc.footprints)))


def test_optimal_plan_keeps_the_tracking_margin_round_a_corner():
    tight, kept = _wall_scenario(0.0), _wall_scenario(2.0)
    near = _closest_to_footprints_m(tight, plan(tight).aircraft[0])
    result = plan(kept)
    far = _closest_to_footprints_m(kept, result.aircraft[0])
    assert near < 2.0  # without a margin the path rounds the corner closer than 2 m
    assert far >= 2.0 - 0.02  # with it, 2 m (0.02 m: between collocation nodes)
    (c,) = clearances(result)
    assert c.held and c.footprint_m == pytest.approx(far, abs=1e-9)
    assert c.margin_m == 2.0


def test_margin_the_free_space_cannot_hold_is_reported_not_refused():
    from test_corridor import narrow_slot_scenario

    sc = narrow_slot_scenario()  # a 4 m slot is the only way: 3 m each side cannot be kept
    assert sc.tracking_margin_m == TRACKING_MARGIN_M and sc.building_offset_m == 0.0
    result = plan_heuristic(sc)
    (c,) = clearances(result)
    assert not c.held and c.footprint_m < 2.0
    feet = shapely.union_all(sc.footprints)
    assert shapely.Point(c.point_m).distance(feet) == pytest.approx(c.footprint_m, abs=1e-6)
    assert c.warning().startswith(f"{c.aircraft_id}: the planned path passes "
                                  f"{c.footprint_m:.2f} m from a footprint at (")
    assert c.warning().endswith(f"inside the tracking margin {TRACKING_MARGIN_M:.2f} m")


def test_plan_file_carries_the_clearance_and_the_margin():
    sc = _wall_scenario(2.0)
    result = plan_heuristic(sc)
    doc = json.loads(dumps_plan(result))
    assert doc["scenario"]["tracking_margin_m"] == 2.0
    got = doc["aircraft"][0]["clearance"]
    assert got["footprint_m"] == pytest.approx(
        _closest_to_footprints_m(sc, result.aircraft[0]), abs=1e-6)
    assert got["tracking_margin_held"] == (got["footprint_m"] >= 2.0 - 1e-3)


def test_tracking_margin_is_read_in_the_scenario_units_and_the_offset_covers_its_share():
    table = open_scenario(target=[[100, 190], [116, 190], [108, 204]], keepouts=WALL,
                          aircraft=[craft("A1", (-50, 0), 0, 0)], offset=1.0)
    table.update(units="ft", tracking_margin=10.0)
    sc = parse_scenario(table, path="ft.toml")
    assert sc.tracking_margin_m == pytest.approx(10 * FT)
    assert sc.extra_clearance_m == pytest.approx(9 * FT)  # the 1 ft offset covers 1 ft of it
    del table["tracking_margin"]
    assert parse_scenario(table, path="ft.toml").tracking_margin_m == TRACKING_MARGIN_M
