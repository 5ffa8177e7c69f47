"""Corridor stage: A* finds a chain to each aircraft's own edge, or says there is none."""

import math

import pytest

from factories import craft, open_scenario
from planner.plan import plan_heuristic
from salvo.errors import ScenarioError
from salvo.scenario import parse_scenario


def test_walled_off_target_has_no_corridor():
    walls = [[[40, 40], [120, 40], [120, 45], [40, 45]],
             [[40, 115], [120, 115], [120, 120], [40, 120]],
             [[40, 40], [45, 40], [45, 120], [40, 120]],
             [[115, 40], [120, 40], [120, 120], [115, 120]]]
    sc = parse_scenario(open_scenario(target=[[80, 90], [70, 70], [90, 70]], keepouts=walls,
                                      aircraft=[craft("A1", (0, 0), 0, 1)]), path="walled.toml")
    with pytest.raises(ScenarioError, match=r"^walled.toml: aircraft\[0\]: A1: no corridor "
                                            r"from its start to target edge 1$"):
        plan_heuristic(sc)


def narrow_slot_scenario():
    """A 4 m slot is the only way north; the turn radius is 12.7 m."""
    walls = [[[-100, 40], [58, 40], [58, 60], [-100, 60]],
             [[62, 40], [300, 40], [300, 60], [62, 60]]]
    return parse_scenario(open_scenario(target=[[200, 150], [190, 130], [210, 130]],
                                        keepouts=walls,
                                        aircraft=[craft("B7", (0, 0), 180, 1,
                                                        final=180.0 - 70)]),
                          path="narrow.toml")


def test_too_narrow_corridor_names_the_aircraft():
    # the funnel bends at the slot's corners and the turn circles there do not fit; the
    # curvature-constrained search flies the slot straight (tests/planner/test_search.py)
    import contextlib

    from planner.mesh import triangulate
    from planner.plan import _flyable_seed

    sc = narrow_slot_scenario()
    mesh = triangulate(sc)
    a = sc.aircraft[0]
    goals = {a.id: mesh.locate(a.arrival_point_m, a.final_heading_rad + math.pi)}
    found = _flyable_seed(sc, mesh, a, goals, lambda stage: contextlib.nullcontext())
    assert found == ("no flyable corridor to target edge 1: every corridor found is too tight "
                     "for turn radius 12.73 m")


def test_corridors_end_at_their_own_edges(paper_plan):
    mesh = paper_plan.mesh
    for ap in paper_plan.aircraft:
        a = ap.aircraft
        last = ap.corridor.coords_m[-1]
        # the arrival point lies on the last triangle's boundary
        from planner.mesh import barycentric

        lam = barycentric(last, a.arrival_point_m)
        assert min(lam) > -1e-9 and min(lam) < 1e-9
        assert ap.corridor.triangles[-1] == mesh.locate(a.arrival_point_m,
                                                        a.final_heading_rad + math.pi)
    finals = [ap.corridor.triangles[-1] for ap in paper_plan.aircraft]
    assert len(set(finals)) == len(finals)
    for ap in paper_plan.aircraft:
        others = set(finals) - {ap.corridor.triangles[-1]}
        assert not others & set(ap.corridor.triangles.tolist())
