"""Mesh stage: constrained Delaunay triangulation of the free space (shapely ≥ 2.1).

Free space = domain − offset keep-outs − target; only the connected component(s) holding the
starts count. Boundary edges are densified first so that long walls do not produce fans of
slivers (a sliver is a corridor no aircraft can fly along). Target edges are not densified: each
target edge stays one mesh edge, so the triangle an aircraft arrives from has the arrival point
on one of its edges.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from functools import cached_property
from itertools import islice

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Point, Polygon
from shapely.prepared import PreparedGeometry, prep
from shapely.strtree import STRtree

from salvo.scenario import Scenario

WELD_M = 1e-9  # vertices closer than this [m] are one (see _index)


@dataclass(frozen=True, eq=False)
class Mesh:
    """Triangulated free space.

    vertices: (V, 2) metres; triangles: (T, 3) vertex indices, counter-clockwise;
    neighbors: (T, 3) triangle across the edge opposite vertex k, −1 on the boundary.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    neighbors: np.ndarray
    free_space: Polygon | MultiPolygon
    _tree: STRtree = field(repr=False)
    _crossable: dict = field(default_factory=dict, init=False, repr=False)

    @cached_property
    def free_tolerant(self) -> PreparedGeometry:
        """Free space grown by 1 µm, prepared: paths ending exactly on a target edge pass."""
        return prep(self.free_space.buffer(1e-6, quad_segs=1))

    @cached_property
    def lists(self) -> tuple[list, list]:
        """(coords (T, 3, 2) [m], neighbors (T, 3)) as Python lists, for scalar inner loops."""
        return self.coords.tolist(), self.neighbors.tolist()

    @cached_property
    def frames(self) -> list[tuple]:
        """Per triangle (ax, ay, bx − ax, by − ay, cx − ax, cy − ay, det) [m, m²]: vertex a,
        edges to b and c, and the determinant barycentric divides by, for scalar loops."""
        v = self.coords
        e = v[:, 1:] - v[:, :1]                      # (T, 2, 2) edges a→b, a→c
        det = e[:, 0, 0] * e[:, 1, 1] - e[:, 1, 0] * e[:, 0, 1]
        return list(zip(*v[:, 0].T.tolist(), *e.reshape(-1, 4).T.tolist(), det.tolist(),
                        strict=True))

    def crossable(self, min_width_m: float) -> list[tuple[tuple, ...]]:
        """Per triangle, the edges A* may cross: (neighbour, ax, ay, dx, dy, width, lo, hi) per
        interior edge k (opposite vertex k) at least min_width_m wide — the edge from a to
        a + d [m] as Python floats; a portal point a + u·d keeps lo ≤ u ≤ hi = 1 − lo,
        lo = min(0.1, 0.25 m / width) (never on a shared vertex). Cached per width."""
        if min_width_m not in self._crossable:
            v = self.coords                              # (T, 3, 2)
            a = v[:, [1, 2, 0]]                          # edge k runs from vertex k+1 ...
            d = v[:, [2, 0, 1]] - a                      # ... to vertex k+2
            width = np.hypot(d[..., 0], d[..., 1])
            keep = (self.neighbors >= 0) & (width >= min_width_m)
            w = width[keep]
            lo = np.minimum(0.1, 0.25 / w)
            rows = zip(self.neighbors[keep].tolist(), a[keep, 0].tolist(), a[keep, 1].tolist(),
                       d[keep, 0].tolist(), d[keep, 1].tolist(), w.tolist(), lo.tolist(),
                       (1.0 - lo).tolist(), strict=True)
            self._crossable[min_width_m] = [tuple(islice(rows, n))
                                            for n in keep.sum(axis=1).tolist()]
        return self._crossable[min_width_m]

    @cached_property
    def coords(self) -> np.ndarray:
        """(T, 3, 2) triangle vertex coordinates [m]."""
        return self.vertices[self.triangles]

    def locate(self, point, heading_rad: float | None = None) -> int:
        """Triangle holding `point` [m]; −1 outside the mesh.

        A point on an edge or vertex belongs to the triangle its heading points into.
        """
        x, y = float(point[0]), float(point[1])
        if heading_rad is not None:
            hit = self._locate_strict(x + 1e-6 * math.cos(heading_rad),
                                      y + 1e-6 * math.sin(heading_rad))
            if hit >= 0:
                return hit
        return self._locate_strict(x, y)

    def distance_bound_m(self, a_m, b_m) -> float:
        """A lower bound [m] on the length of any path from a_m to b_m [m] in the free space
        (inf when they are not connected; the straight distance when either lies off the mesh).

        Any such path crosses a chain of triangles; where it crosses an edge at p its length
        is at least |a − p| + |p − b| ≥ that edge's least value of it (`_edge_bounds`). So the
        path is at least as long as its chain's largest edge bound, and a bottleneck Dijkstra
        over the triangles gives the smallest such largest bound over all chains: 1–2 ms on
        helsinki_block, often tighter than planner.search's grid distance."""
        a = (float(a_m[0]), float(a_m[1]))
        b = (float(b_m[0]), float(b_m[1]))
        ta, tb = self._locate_strict(*a), self._locate_strict(*b)
        base = math.dist(a, b)
        if ta < 0 or tb < 0:
            return base
        edge = _edge_bounds(self.coords, a, b).tolist()
        _, neighbors = self.lists
        best = {ta: base}
        heap = [(base, ta)]
        while heap:
            c, t = heapq.heappop(heap)
            if t == tb:
                return c
            if c > best[t]:
                continue
            for u, e in zip(neighbors[t], edge[t], strict=True):
                cu = max(c, e)
                if u >= 0 and cu < best.get(u, math.inf):
                    best[u] = cu
                    heapq.heappush(heap, (cu, u))
        return math.inf

    def _locate_strict(self, x: float, y: float) -> int:
        coords, _ = self.lists
        best, best_score = -1, -math.inf
        cand = self._tree.query(shapely.points((x, y)), predicate="intersects")
        for t in sorted(cand.tolist()):
            score = min(barycentric(coords[t], (x, y)))
            if score > best_score:
                best, best_score = t, score
        return best if best_score >= -1e-9 else -1


def _edge_bounds(coords: np.ndarray, a, b) -> np.ndarray:
    """(T, 3) least |a − p| + |p − b| [m] over the points p of each triangle edge k (opposite
    vertex k; coords (T, 3, 2) [m]). Along the edge the sum is convex, least where the line
    from a to b — or to b mirrored in the edge's line when both lie on one side — meets it;
    that point clamped to the edge. An edge on the line through a and b gets |a − b|."""
    p0 = coords[:, [1, 2, 0]]
    d = coords[:, [2, 0, 1]] - p0
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    side_a, side_b = ((a - p0) * n).sum(-1), ((b - p0) * n).sum(-1)
    nn = np.maximum((n * n).sum(-1), 1e-300)
    mirror = np.where((side_a * side_b > 0)[..., None], (2 * side_b / nn)[..., None] * n, 0.0)
    e = b - mirror - a
    den = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    w = a - p0
    num = w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]
    ok = np.abs(den) > 1e-12
    t = np.clip(num / np.where(ok, den, 1.0), 0.0, 1.0)
    p = p0 + t[..., None] * d
    least = np.linalg.norm(p - a, axis=-1) + np.linalg.norm(p - b, axis=-1)
    return np.where(ok, least, math.dist(a, b))


def barycentric(tri, p) -> tuple[float, float, float]:
    """Barycentric weights of point p [m] in triangle tri ((3, 2) array or lists) [m]."""
    (ax, ay), (bx, by), (cx, cy) = tri
    det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
    l1 = ((p[0] - ax) * (cy - ay) - (cx - ax) * (p[1] - ay)) / det
    l2 = ((bx - ax) * (p[1] - ay) - (p[0] - ax) * (by - ay)) / det
    return 1.0 - l1 - l2, l1, l2


def triangulate(scenario: Scenario, *, max_edge_m: float | None = None) -> Mesh:
    """Constrained Delaunay triangulation of the scenario's free space.

    max_edge_m: boundary densification length [m]; default two minimum turn radii (shorter
    edges cost CDT time, which grows faster than linearly with the vertex count).
    """
    if max_edge_m is None:
        max_edge_m = 2.0 * scenario.limits.min_turn_radius_m
    walls = shapely.segmentize(scenario.domain.difference(scenario.keepout_union), max_edge_m)
    free = _start_components(walls.difference(scenario.target), scenario)
    tris = shapely.constrained_delaunay_triangles(free)
    verts, tri_idx = _index(tris)
    return Mesh(verts, tri_idx, _neighbors(tri_idx), free,
                STRtree(shapely.polygons(verts[tri_idx])))


def _start_components(free, scenario: Scenario) -> Polygon | MultiPolygon:
    """The connected components of `free` that hold at least one start."""
    starts = [Point(a.start_m) for a in scenario.aircraft]
    keep = [p for p in getattr(free, "geoms", [free])
            if isinstance(p, Polygon) and any(p.intersects(s) for s in starts)]
    return MultiPolygon(keep) if len(keep) > 1 else (keep[0] if keep else Polygon())


def _index(tris) -> tuple[np.ndarray, np.ndarray]:
    """Shared vertex table for shapely's triangle polygons; triangles made counter-clockwise.

    Vertices closer than WELD_M are one vertex: a keep-out union can hold such a pair (two
    overlapping boxes gave corners 4e-16 m apart), and the sliver triangle the triangulation
    makes between them, if merely dropped, would leave its two neighbours unlinked.
    """
    coords = shapely.get_coordinates(tris).reshape(-1, 4, 2)[:, :3, :]
    flat = np.ascontiguousarray(coords.reshape(-1, 2))
    keys, inverse = np.unique(flat.view(np.complex128).ravel(), return_inverse=True)
    verts = np.column_stack([keys.real, keys.imag])
    tri_idx = _weld(verts, inverse).reshape(-1, 3)
    v = verts[tri_idx]
    cross = ((v[:, 1, 0] - v[:, 0, 0]) * (v[:, 2, 1] - v[:, 0, 1])
             - (v[:, 1, 1] - v[:, 0, 1]) * (v[:, 2, 0] - v[:, 0, 0]))
    keep = np.abs(cross) > 1e-12
    tri_idx = tri_idx[keep]
    cw = cross[keep] < 0
    tri_idx[cw] = tri_idx[cw][:, [0, 2, 1]]
    return verts, tri_idx


def _weld(verts: np.ndarray, index: np.ndarray) -> np.ndarray:
    """`index` (T·3,) into `verts` with the two ends of every triangle edge shorter than
    WELD_M [m] made one vertex (the lowest-numbered of its cluster; unused rows stay)."""
    tri = index.reshape(-1, 3)
    ends = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    d = verts[ends[:, 0]] - verts[ends[:, 1]]
    short = ends[np.hypot(d[:, 0], d[:, 1]) < WELD_M]
    if not len(short):
        return index
    root = np.arange(len(verts))
    for i, j in sorted(map(sorted, short.tolist())):
        while root[i] != i:
            i = root[i]
        while root[j] != j:
            j = root[j]
        root[max(i, j)] = min(i, j)
    for k in np.unique(short):  # increasing, and each root is below its members
        root[k] = root[root[k]]
    return root[index]


def _neighbors(tri_idx: np.ndarray) -> np.ndarray:
    """(T, 3) triangle across the edge opposite each vertex; −1 where none."""
    n = len(tri_idx)
    # edge k of triangle t joins the two vertices other than vertex k
    u = tri_idx[:, [1, 2, 0]].ravel()
    v = tri_idx[:, [2, 0, 1]].ravel()
    lo, hi = np.minimum(u, v), np.maximum(u, v)
    key = lo * (int(tri_idx.max()) + 1) + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = np.flatnonzero(ks[1:] == ks[:-1])
    nb = -np.ones(3 * n, dtype=np.int64)
    a, b = order[same], order[same + 1]
    nb[a] = b // 3
    nb[b] = a // 3
    return nb.reshape(n, 3)
