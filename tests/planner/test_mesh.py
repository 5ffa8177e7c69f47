"""Mesh stage: the triangulation covers exactly the free space; adjacency and point location."""

import math

import numpy as np
import pytest
import shapely

from planner.mesh import barycentric, triangulate
from salvo.scenario import FT


def test_triangles_tile_the_free_space(paper_plan):
    _assert_tiles(paper_plan.mesh)


def _assert_tiles(mesh):
    tiles = shapely.polygons(mesh.coords)
    assert abs(shapely.area(tiles).sum() - mesh.free_space.area) < 1e-6 * mesh.free_space.area
    union = shapely.union_all(tiles)
    assert union.symmetric_difference(mesh.free_space).area < 1e-6


def test_neighbors_are_symmetric_and_share_an_edge(paper_plan):
    mesh = paper_plan.mesh
    for t, row in enumerate(mesh.neighbors):
        for k, n in enumerate(row):
            if n < 0:
                continue
            assert t in mesh.neighbors[n]
            edge = set(mesh.triangles[t].tolist()) - {int(mesh.triangles[t][k])}
            assert edge <= set(mesh.triangles[n].tolist())


def test_triangles_are_counter_clockwise(paper_plan):
    v = paper_plan.mesh.coords
    cross = ((v[:, 1, 0] - v[:, 0, 0]) * (v[:, 2, 1] - v[:, 0, 1])
             - (v[:, 1, 1] - v[:, 0, 1]) * (v[:, 2, 0] - v[:, 0, 0]))
    assert (cross > 0).all()


def test_start_on_a_mesh_edge_belongs_to_the_triangle_its_heading_enters(paper_scenario):
    """The reference trap: (60, 60) ft lies on the edge (0, 0)–(140, 140) ft."""
    mesh = triangulate(paper_scenario)
    start = np.array([60 * FT, 60 * FT])
    for heading in (0.0, math.pi / 2, math.pi, -math.pi / 2, math.pi / 4 + 0.1):
        t = mesh.locate(start, heading)
        ahead = start + 1e-3 * np.array([math.cos(heading), math.sin(heading)])
        if mesh.locate(ahead) >= 0:
            assert min(barycentric(mesh.coords[t], ahead)) >= -1e-9


def test_only_the_component_holding_the_starts_is_meshed():
    from factories import craft, open_scenario
    from salvo.scenario import parse_scenario

    # a closed box far from the start encloses a pocket of free space
    walls = [[[150, 150], [200, 150], [200, 155], [150, 155]],
             [[150, 195], [200, 195], [200, 200], [150, 200]],
             [[150, 150], [155, 150], [155, 200], [150, 200]],
             [[195, 150], [200, 150], [200, 200], [195, 200]]]
    sc = parse_scenario(open_scenario(target=[[0, 100], [-10, 80], [10, 80]], keepouts=walls,
                                      aircraft=[craft("A1", (0, 0), 90, 1)]))
    mesh = triangulate(sc)
    assert not mesh.free_space.contains(shapely.Point(175, 175))
    assert mesh.locate((175, 175)) == -1


def test_overlapping_keepouts_mesh_without_an_unlinked_interior_edge():
    """Two boxes overlapping at the origin: their offset union has corners 4e-16 m apart and
    the triangulation a sliver between them. Every edge without a neighbour must lie on the
    free space's boundary, else a path walked through the mesh stops there."""
    from factories import craft, open_scenario
    from salvo.scenario import parse_scenario

    sc = parse_scenario(open_scenario(
        target=[[150, 165], [135, 140], [165, 140]], offset=3.0,
        keepouts=[[[0.0, 0.0], [5.0, 0.0], [5.0, 5.0], [0.0, 5.0]],
                  [[0.0, 0.0], [42.95800380735706, 0.0], [42.95800380735706, 5.0],
                   [0.0, 5.0]]],
        aircraft=[craft("A1", (-60, -60), 0, 0)]))
    mesh = triangulate(sc)
    rim = mesh.free_space.boundary
    for t, row in enumerate(mesh.neighbors):
        for k in np.flatnonzero(row < 0):
            a, b = np.delete(mesh.coords[t], k, axis=0)
            assert rim.distance(shapely.Point((a + b) / 2)) < 1e-9, (t, a, b)
    _assert_tiles(mesh)


def test_crossable_edges_are_the_wide_interior_portals(paper_plan):
    mesh = paper_plan.mesh
    min_width = 3.0
    table = mesh.crossable(min_width)
    assert mesh.crossable(min_width) is table  # cached per width
    count = 0
    for t, row in enumerate(mesh.neighbors.tolist()):
        edges = {n: k for k, n in enumerate(row) if n >= 0}
        for n, ax, ay, dx, dy, width, lo, hi in table[t]:
            k = edges[n]  # the edge opposite vertex k, from vertex k + 1 to vertex k + 2
            assert (ax, ay) == tuple(mesh.coords[t][(k + 1) % 3])
            np.testing.assert_allclose((ax + dx, ay + dy), mesh.coords[t][(k + 2) % 3])
            assert width == math.hypot(dx, dy) >= min_width
            assert lo == min(0.1, 0.25 / width) and hi == 1.0 - lo
        count += len(table[t])
    v = mesh.coords
    widths = np.hypot(*(v[:, [2, 0, 1]] - v[:, [1, 2, 0]]).transpose(2, 0, 1))
    assert count == int(((mesh.neighbors >= 0) & (widths >= min_width)).sum())


def test_frames_hold_each_triangle_vertex_edges_and_determinant(paper_plan):
    mesh = paper_plan.mesh
    for tri, (ax, ay, bx, by, cx, cy, det) in zip(mesh.coords, mesh.frames, strict=True):
        np.testing.assert_allclose([[ax, ay], [ax + bx, ay + by], [ax + cx, ay + cy]], tri,
                                   atol=1e-9)
        assert det == pytest.approx(2 * shapely.Polygon(tri).area)


def _shortest_free_path_m(free, a, b) -> float:
    """The exact shortest path [m] from a to b inside `free` (polygon): Dijkstra over the
    visibility graph of its boundary vertices and the two points (the shortest path bends
    only at boundary vertices)."""
    from scipy.sparse.csgraph import dijkstra

    rings = [free.exterior, *free.interiors]
    nodes = np.vstack([a, b, *[np.asarray(r.coords)[:-1] for r in rings]])
    i, j = np.triu_indices(len(nodes), k=1)
    lines = shapely.linestrings(np.stack([nodes[i], nodes[j]], axis=1))
    grown = free.buffer(1e-6, quad_segs=1)
    shapely.prepare(grown)
    seen = shapely.covers(grown, lines)
    w = np.zeros((len(nodes), len(nodes)))
    w[i[seen], j[seen]] = np.linalg.norm(nodes[i[seen]] - nodes[j[seen]], axis=1)
    return float(dijkstra(w, directed=False, indices=0)[1])


def test_distance_bound_never_exceeds_the_shortest_free_path_and_is_tight(paper_plan):
    """The mesh's bottleneck bound (the search's cheap pruning) against the exact shortest
    path: a true lower bound for every pair, most of the detour round buildings seen."""
    mesh = paper_plan.mesh
    free = mesh.free_space
    rng = np.random.default_rng(7)
    x0, y0, x1, y1 = free.bounds
    pairs = []
    while len(pairs) < 40:
        p, q = rng.uniform((x0, y0), (x1, y1), size=(2, 2))
        if free.contains(shapely.points(p)) and free.contains(shapely.points(q)):
            pairs.append((p, q))
    ratios, detours = [], 0
    for p, q in pairs:
        exact = _shortest_free_path_m(free, p, q)
        bound = mesh.distance_bound_m(p, q)
        assert math.dist(p, q) - 1e-9 <= bound <= exact + 1e-6
        if exact > 1.02 * math.dist(p, q):  # blocked: the straight line crosses a keep-out
            detours += 1
            ratios.append((bound - math.dist(p, q)) / (exact - math.dist(p, q)))
    assert detours >= 10
    assert np.median(ratios) >= 0.8, ratios  # measured 0.93: most of a detour is seen


def test_distance_bound_is_inf_between_unconnected_components():
    from factories import craft, open_scenario
    from salvo.scenario import parse_scenario

    # a wall across the whole domain; one aircraft starts on either side, so both are meshed
    wall = [[-100, 140], [300, 140], [300, 160], [-100, 160]]
    sc = parse_scenario(open_scenario(target=[[0, 100], [-10, 80], [10, 80]], keepouts=[wall],
                                      aircraft=[craft("A1", (0, 0), 90, 1),
                                                craft("A2", (0, 250), 270, 2)]))
    mesh = triangulate(sc)
    assert mesh.distance_bound_m((0, 0), (0, 250)) == math.inf
    assert mesh.distance_bound_m((0, 0), (50, 0)) == pytest.approx(50.0)
