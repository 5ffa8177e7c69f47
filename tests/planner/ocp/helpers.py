"""Hand-built corridors for the optimal-control tests (metres, the paper's limits)."""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.strtree import STRtree

from planner.corridor import corridor_from_triangles
from planner.dubins import Seed
from planner.mesh import Mesh
from planner.path import Segment
from salvo.scenario import FT, Aircraft, Limits

LIMITS = Limits(10 * FT, 30 * FT, math.radians(45), math.radians(10), 5 * FT)


def mesh_from(vertices, triangles) -> Mesh:
    """A Mesh of the given CCW triangles (neighbours across the edge opposite each vertex)."""
    verts = np.asarray(vertices, dtype=float)
    tris = np.asarray(triangles, dtype=np.int64)
    nb = -np.ones_like(tris)
    for t, tri in enumerate(tris):
        for k in range(3):
            edge = {int(tri[(k + 1) % 3]), int(tri[(k + 2) % 3])}
            for u, other in enumerate(tris):
                if u != t and edge <= set(other.tolist()):
                    nb[t, k] = u
    polys = shapely.polygons(verts[tris])
    return Mesh(verts, tris, nb, shapely.union_all(polys), STRtree(polys))


def strip(length_m: float = 100.0, width_m: float = 20.0, cells: int = 4):
    """A straight strip along +x split into 2·cells triangles, and its corridor."""
    xs = np.linspace(0.0, length_m, cells + 1)
    verts = [(x, 0.0) for x in xs] + [(x, width_m) for x in xs]
    top = cells + 1
    tris = []
    for i in range(cells):
        tris.append((i, i + 1, top + i))
        tris.append((i + 1, top + i + 1, top + i))
    mesh = mesh_from(verts, tris)
    return mesh, corridor_from_triangles(mesh, "S", list(range(2 * cells)))


def aircraft(start, heading, edge, final_heading, *, speed=30 * FT, ident="S") -> Aircraft:
    mid = tuple((np.asarray(edge[0]) + np.asarray(edge[1])) / 2)
    return Aircraft(ident, tuple(start), heading, speed, 30.0, 0, tuple(map(tuple, edge)), mid,
                    final_heading)


def seed_of(segments, ident="S") -> Seed:
    length = sum(s.length_m for s in segments)
    return Seed(ident, tuple(segments), LIMITS.min_turn_radius_m, length,
                length / LIMITS.v_max_m_s, 1.0, np.zeros((0, 2)))


def line(start, heading, length) -> Segment:
    return Segment(tuple(start), heading, length, 0.0)




def l_corridor():
    """An L-shaped corridor (east, then north; 30 m wide), a start pose in its first triangle
    and a seed (line, left turn of the minimum radius, line) lying inside it."""
    verts = [(0, 0), (30, 0), (60, 0), (60, 30), (30, 30), (0, 30), (60, 60), (30, 60),
             (60, 90), (30, 90)]
    tris = [(0, 1, 5), (1, 4, 5), (1, 2, 3), (1, 3, 4), (4, 3, 6), (4, 6, 7), (7, 6, 8),
            (7, 8, 9)]
    mesh = mesh_from(verts, tris)
    corridor = corridor_from_triangles(mesh, "L", [0, 1, 3, 4, 5, 6, 7])
    r = LIMITS.min_turn_radius_m
    start = (5.0, 15.0)
    xc = 45.0 - r
    segs = [line(start, 0.0, xc - start[0]), Segment((xc, 15.0), 0.0, r * math.pi / 2, 1 / r),
            line((45.0, 15.0 + r), math.pi / 2, 90.0 - 15.0 - r)]
    ac = aircraft(start, 0.0, ((60.0, 90.0), (30.0, 90.0)), math.pi / 2, ident="L")
    return mesh, corridor, ac, seed_of(segs, "L")
