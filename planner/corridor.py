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
from functools import cached_property

import numpy as np
from shapely.geometry import Polygon

from planner.mesh import Mesh, barycentric


@dataclass(frozen=True, eq=False)
class Corridor:
    """A chain of adjacent triangles from start to target edge.

    triangles: (K,) mesh triangle ids in flight order; coords_m: (K, 3, 2) their vertices
    (counter-clockwise) [m]; portals_m: (K−1, 2, 2) the edge shared by triangles k and k+1,
    as (right, left) endpoints seen flying along the corridor [m]; opposite: (K−1, 2) index
    (0..2) of the vertex opposite that edge in triangle k and in triangle k+1 (its
    barycentric weight is 0 on the portal).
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

    @cached_property
    def portal_points(self) -> tuple[list, list]:
        """(right, left) portal ends as lists of (x, y) tuples [m], for scalar loops."""
        return (list(map(tuple, self.portals_m[:, 0].tolist())),
                list(map(tuple, self.portals_m[:, 1].tolist())))


def corridor_from_triangles(mesh: Mesh, aircraft_id: str, triangles) -> Corridor:
    """Build the Corridor record for a chain of adjacent mesh triangles."""
    tris = np.asarray(triangles, dtype=np.int64)
    _, nbrs = mesh.lists
    chain = tris.tolist()
    opposite = [(nbrs[t0].index(t1), nbrs[t1].index(t0))
                for t0, t1 in zip(chain[:-1], chain[1:], strict=True)]
    opp = np.array(opposite, dtype=np.int64).reshape(-1, 2)
    coords = mesh.coords[tris]
    k0 = opp[:, 0]
    idx = np.arange(len(k0))
    portals = np.stack([coords[idx, (k0 + 1) % 3], coords[idx, (k0 + 2) % 3]], axis=1)
    return Corridor(aircraft_id, tris, coords, portals.reshape(-1, 2, 2), opp)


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
    table = mesh.crossable(min_width_m)
    gx, gy = float(goal_point_m[0]), float(goal_point_m[1])
    px, py = float(start_m[0]), float(start_m[1])
    w2 = width_weight_m ** 2
    best_g = [math.inf] * len(table)
    for b in barred - {goal_tri}:
        best_g[b] = -math.inf  # never entered
    best_g[start_tri] = 0.0
    parent = [-1] * len(table)
    point: list = [None] * len(table)
    point[start_tri] = (px, py)
    heap = [(math.hypot(gx - px, gy - py), 0.0, start_tri)]
    hypot, push, pop = math.hypot, heapq.heappush, heapq.heappop
    while heap:
        _, g, t = pop(heap)
        if t == goal_tri:
            chain = [t]
            while chain[-1] != start_tri:
                chain.append(parent[chain[-1]])
            return corridor_from_triangles(mesh, aircraft_id, chain[::-1])
        if g > best_g[t]:
            continue
        px, py = point[t]
        rx, ry = gx - px, gy - py
        for n, ax, ay, dx, dy, width, lo, hi in table[t]:
            if best_g[n] <= g:
                continue  # a step costs ≥ 0: n cannot improve (its parent; barred)
            # portal point: where p→goal crosses the portal, else the end nearer that line,
            # kept in [lo, hi] (never on a shared vertex)
            ex, ey = ax - px, ay - py
            den = rx * dy - ry * dx
            s = (ex * dy - ey * dx) / den if den > 1e-12 or den < -1e-12 else -1.0
            if 0.0 <= s <= 1.0:
                u = (ex * ry - ey * rx) / den
                u = lo if u < lo else hi if u > hi else u
            else:
                bx, by = ax + dx, ay + dy
                da = hypot(ex, ey) + hypot(ax - gx, ay - gy)
                db = hypot(bx - px, by - py) + hypot(bx - gx, by - gy)
                u = lo if da <= db else hi
            qx, qy = ax + u * dx, ay + u * dy
            ng = g + hypot(qx - px, qy - py) + w2 / width
            if ng < best_g[n]:
                best_g[n] = ng
                parent[n] = t
                point[n] = (qx, qy)
                push(heap, (ng + hypot(gx - qx, gy - qy), ng, n))
    return None


def corridor_along_path(mesh: Mesh, aircraft_id: str, points_m: np.ndarray,
                        start_heading_rad: float, *,
                        arc_s_m: np.ndarray | None = None) -> tuple[Corridor, np.ndarray]:
    """The chain of triangles a polyline (N, 2) [m] crosses, in order (exact segment walk),
    and where along the path each is entered: (K,) arc lengths [m] (`arc_s_m` (N,) gives the
    path's arc length at each point, default the chord lengths; crossings interpolate it).

    Used to make each aircraft's final corridor the triangles its flyable seed actually
    crosses, so the corridor always contains the seed path.
    """
    t = mesh.locate(points_m[0], start_heading_rad)
    if t < 0:
        raise ValueError(f"{aircraft_id}: path start {points_m[0]} is outside the mesh")
    if arc_s_m is None:
        arc_s_m = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points_m, axis=0),
                                                                  axis=1))])
    chain, entry = [t], [float(arc_s_m[0])]
    coords, nbrs = mesh.lists
    frames = mesh.frames
    pts, arc = points_m.tolist(), arc_s_m.tolist()
    for i, (p, q) in enumerate(zip(pts[:-1], pts[1:], strict=True)):
        for _ in range(len(coords)):
            # barycentric(coords[t], q) written out: most points stay in the triangle
            ax, ay, ubx, uby, ucx, ucy, det = frames[t]
            qx, qy = q[0] - ax, q[1] - ay
            l1 = (qx * ucy - ucx * qy) / det
            l2 = (ubx * qy - qx * uby) / det
            if l1 >= -1e-9 and l2 >= -1e-9 and 1.0 - l1 - l2 >= -1e-9:
                break
            lq = (1.0 - l1 - l2, l1, l2)
            lp = barycentric(coords[t], p)
            exits = [(lp[k] / (lp[k] - lq[k]), k) for k in range(3)
                     if lq[k] < -1e-12 and lp[k] >= -1e-12 and nbrs[t][k] >= 0]
            if not exits:
                raise ValueError(f"{aircraft_id}: path leaves the free space near {q}")
            frac, k = min(exits)
            t = nbrs[t][k]
            chain.append(t)
            entry.append(arc[i] + min(max(frac, 0.0), 1.0) * (arc[i + 1] - arc[i]))
    return corridor_from_triangles(mesh, aircraft_id, chain), np.array(entry)
