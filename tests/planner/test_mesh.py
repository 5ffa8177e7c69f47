"""Mesh stage: the triangulation covers exactly the free space; adjacency and point location."""

import math

import numpy as np
import shapely

from planner.mesh import barycentric, triangulate
from salvo.scenario import FT


def test_triangles_tile_the_free_space(paper_plan):
    mesh = paper_plan.mesh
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
