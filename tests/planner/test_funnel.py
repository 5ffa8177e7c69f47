"""Funnel stage: string pulling equals the visibility-graph shortest path."""

import heapq
import itertools
import math

import numpy as np
import shapely
from shapely.geometry import LineString

from factories import craft, open_scenario
from planner.corridor import find_corridor
from planner.funnel import string_pull
from planner.mesh import triangulate
from salvo.scenario import parse_scenario


def _visibility_shortest(free, start, goal, corners):
    nodes = [tuple(start), tuple(goal), *map(tuple, corners)]
    prepared = shapely.prepared.prep(free.buffer(1e-7))
    dist = {0: 0.0}
    heap = [(0.0, 0)]
    while heap:
        d, i = heapq.heappop(heap)
        if i == 1:
            return d
        if d > dist.get(i, math.inf):
            continue
        for j in range(len(nodes)):
            if j == i or not prepared.covers(LineString([nodes[i], nodes[j]])):
                continue
            nd = d + math.dist(nodes[i], nodes[j])
            if nd < dist.get(j, math.inf):
                dist[j] = nd
                heapq.heappush(heap, (nd, j))
    return math.inf


def test_funnel_equals_visibility_graph_shortest_path():
    blocks = [[[20, -60], [40, -60], [40, 60], [20, 60]],
              [[80, 0], [100, 0], [100, 150], [80, 150]],
              [[130, -50], [150, -50], [150, 40], [130, 40]]]
    sc = parse_scenario(open_scenario(target=[[200, 30], [190, 10], [210, 10]], keepouts=blocks,
                                      aircraft=[craft("A1", (-50, 0), 0, 1)]))
    mesh = triangulate(sc)
    a = sc.aircraft[0]
    goal_tri = mesh.locate(a.arrival_point_m, a.final_heading_rad + math.pi)
    corridor = find_corridor(mesh, "A1", a.start_m, 0.0, goal_tri, a.arrival_point_m)
    funnel = string_pull(corridor, a.start_m, a.arrival_point_m)
    corners = list(itertools.chain.from_iterable(k.exterior.coords[:-1] for k in sc.keepouts))
    corners += list(sc.target.exterior.coords[:-1])
    best = _visibility_shortest(mesh.free_space, a.start_m, a.arrival_point_m, corners)
    assert abs(funnel.length_m - best) < 1e-6
    # the path stays in the free space and only bends at keep-out corners
    assert mesh.free_space.buffer(1e-7).covers(LineString(funnel.points_m))
    for p in funnel.points_m[1:-1]:
        assert min(math.dist(p, c) for c in corners) < 1e-9


def test_straight_corridor_has_no_corners():
    sc = parse_scenario(open_scenario(target=[[100, 10], [90, -10], [110, -10]],
                                      aircraft=[craft("A1", (0, -50), 0, 1)]))
    mesh = triangulate(sc)
    a = sc.aircraft[0]
    goal_tri = mesh.locate(a.arrival_point_m, a.final_heading_rad + math.pi)
    corridor = find_corridor(mesh, "A1", a.start_m, 0.0, goal_tri, a.arrival_point_m)
    funnel = string_pull(corridor, a.start_m, a.arrival_point_m)
    assert len(funnel.points_m) == 2
    np.testing.assert_allclose(funnel.length_m, math.dist(a.start_m, a.arrival_point_m))


def test_prefix_walk_equals_pulling_through_the_truncated_corridor(paper_plan):
    """FunnelWalk.to(q, k) reuses one walk; it must match string pulling from scratch through
    the corridor's first k + 1 triangles, point for point."""
    from planner.corridor import corridor_from_triangles
    from planner.funnel import FunnelWalk

    for ap in paper_plan.aircraft:
        corridor, start = ap.corridor, ap.aircraft.start_m
        walk = FunnelWalk(corridor, start)
        for k in range(len(corridor.triangles)):
            q = corridor.coords_m[k].mean(axis=0)
            got = walk.to(q, k)
            truncated = corridor_from_triangles(paper_plan.mesh, ap.aircraft.id,
                                                corridor.triangles[:k + 1])
            want = string_pull(truncated, start, q)
            np.testing.assert_array_equal(got.points_m, want.points_m)
            np.testing.assert_array_equal(got.sides, want.sides)
        np.testing.assert_array_equal(walk.to(ap.aircraft.arrival_point_m).points_m,
                                      string_pull(corridor, start,
                                                  ap.aircraft.arrival_point_m).points_m)
