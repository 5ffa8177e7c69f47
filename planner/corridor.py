"""Corridor stage (the paper's Connected Simplex Corridor): A* over mesh triangles.

From the triangle holding an aircraft's start to the triangle adjacent to its own target edge.
g = path length through portal points, h = Euclidean distance to the arrival point (admissible,
so A* returns the best corridor under that metric). Portals narrower than the scenario's
`min_portal_width_m` are not crossed.

Multi-aircraft ("modified A*"): corridors are kept distinct by construction — each aircraft's
goal is the one triangle touching its own target edge, and the goal triangles of the other
aircraft are barred from its search, so no corridor threads through another aircraft's gate
(their final approaches, where they converge on the target, never share a triangle).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon

from planner.mesh import Mesh, barycentric


@dataclass(frozen=True, eq=False)
class Corridor:
    """A chain of adjacent triangles from start to target edge.

    triangles: (K,) mesh triangle ids in flight order; coords_m: (K, 3, 2) their vertices
    (counter-clockwise) [m]; portals_m: (K−1, 2, 2) the shared edge between triangle k and
    k+1 [m]; opposite: (K−1, 2) index (0..2) of the vertex opposite that shared edge in
    triangle k and in triangle k+1 (its barycentric weight is 0 on the portal).
    """

    aircraft_id: str
    triangles: np.ndarray
    coords_m: np.ndarray
    portals_m: np.ndarray
    opposite: np.ndarray

    @property
    def polygon(self) -> Polygon:
        """Union of the corridor triangles [m]."""
        import shapely

        return shapely.union_all(shapely.polygons(self.coords_m))


def corridor_from_triangles(mesh: Mesh, aircraft_id: str, triangles) -> Corridor:
    """Build the Corridor record for a chain of adjacent mesh triangles."""
    tris = np.asarray(triangles, dtype=np.int64)
    portals, opposite = [], []
    for t0, t1 in zip(tris[:-1], tris[1:], strict=True):
        k0 = int(np.flatnonzero(mesh.neighbors[t0] == t1)[0])
        k1 = int(np.flatnonzero(mesh.neighbors[t1] == t0)[0])
        a, b = _edge_vertices(mesh, t0, k0)
        portals.append(mesh.vertices[[a, b]])
        opposite.append((k0, k1))
    return Corridor(aircraft_id, tris, mesh.coords[tris],
                    np.array(portals, dtype=float).reshape(-1, 2, 2),
                    np.array(opposite, dtype=np.int64).reshape(-1, 2))


def _edge_vertices(mesh: Mesh, t: int, k: int) -> tuple[int, int]:
    """Vertex ids of the edge of triangle t opposite its vertex k."""
    tri = mesh.triangles[t]
    return int(tri[(k + 1) % 3]), int(tri[(k + 2) % 3])


def find_corridor(mesh: Mesh, aircraft_id: str, start_m, start_heading_rad: float,
                  goal_tri: int, goal_point_m, *, barred=frozenset(),
                  min_width_m: float = 0.0, width_weight_m: float = 0.0) -> Corridor | None:
    """A* from the start triangle to `goal_tri`; None when no corridor exists.

    width_weight_m: extra cost width_weight_m²/width per portal crossed [m], steering corridors
    away from narrow slivers (0 = the paper's plain length metric).
    """
    start_tri = mesh.locate(start_m, start_heading_rad)
    if start_tri < 0 or goal_tri < 0:
        return None
    goal = np.asarray(goal_point_m, dtype=float)
    start = np.asarray(start_m, dtype=float)
    verts = mesh.vertices
    best_g = {start_tri: 0.0}
    parent: dict[int, int] = {}
    point = {start_tri: start}
    heap = [(float(np.linalg.norm(goal - start)), 0.0, start_tri)]
    while heap:
        _, g, t = heapq.heappop(heap)
        if t == goal_tri:
            chain = [t]
            while chain[-1] != start_tri:
                chain.append(parent[chain[-1]])
            return corridor_from_triangles(mesh, aircraft_id, chain[::-1])
        if g > best_g.get(t, math.inf):
            continue
        here = point[t]
        for k in range(3):
            n = int(mesh.neighbors[t, k])
            if n < 0 or (n in barred and n != goal_tri):
                continue
            a, b = _edge_vertices(mesh, t, k)
            pa, pb = verts[a], verts[b]
            width = float(np.linalg.norm(pb - pa))
            if width < min_width_m:
                continue
            p = _closest_on_segment(here, goal, pa, pb)
            step = float(np.linalg.norm(p - here))
            if width_weight_m > 0:
                step += width_weight_m ** 2 / max(width, 1e-9)
            ng = g + step
            if ng < best_g.get(n, math.inf):
                best_g[n] = ng
                parent[n] = t
                point[n] = p
                heapq.heappush(heap, (ng + float(np.linalg.norm(goal - p)), ng, n))
    return None


def _closest_on_segment(p, q, a, b) -> np.ndarray:
    """Portal point: where segment p→q crosses portal a–b, else the nearer portal end,
    pulled 10 % inwards so consecutive portal points never sit on a shared vertex."""
    d = b - a
    r = q - p
    den = r[0] * d[1] - r[1] * d[0]
    if abs(den) > 1e-12:
        u = ((a[0] - p[0]) * r[1] - (a[1] - p[1]) * r[0]) / den
        s = ((a[0] - p[0]) * d[1] - (a[1] - p[1]) * d[0]) / den
        if 0.0 <= s <= 1.0:
            return a + float(np.clip(u, 0.1, 0.9)) * d
    u = 0.1 if np.linalg.norm(a - p) + np.linalg.norm(a - q) <= \
        np.linalg.norm(b - p) + np.linalg.norm(b - q) else 0.9
    return a + u * d


def corridor_along_path(mesh: Mesh, aircraft_id: str, points_m: np.ndarray,
                        start_heading_rad: float) -> tuple[Corridor, np.ndarray]:
    """The chain of triangles a polyline (N, 2) [m] crosses, in order (exact segment walk),
    and the 1-based corridor phase of each point (N,).

    Used to make each aircraft's final corridor the triangles its flyable seed actually
    crosses, so the corridor always contains the seed path.
    """
    t = mesh.locate(points_m[0], start_heading_rad)
    if t < 0:
        raise ValueError(f"{aircraft_id}: path start {points_m[0]} is outside the mesh")
    chain = [t]
    phase = np.ones(len(points_m), dtype=np.int64)
    coords = mesh.coords
    for i, (p, q) in enumerate(zip(points_m[:-1], points_m[1:], strict=True), start=1):
        for _ in range(len(mesh.triangles)):
            lq = barycentric(coords[t], q)
            if lq.min() >= -1e-9:
                break
            lp = barycentric(coords[t], p)
            exits = [(lp[k] / (lp[k] - lq[k]), k) for k in range(3) if lq[k] < -1e-12
                     and mesh.neighbors[t, k] >= 0]
            if not exits:
                raise ValueError(f"{aircraft_id}: path leaves the free space near {q}")
            t = int(mesh.neighbors[t, min(exits)[1]])
            chain.append(t)
        phase[i] = len(chain)
    return corridor_from_triangles(mesh, aircraft_id, chain), phase

