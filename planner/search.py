"""Search stage: curvature-constrained hybrid A* in the free space, as a flyable seed.

What: a search over poses (x [m], y [m], heading [rad]) whose moves are arcs of the minimum
turn radius R to the left or right and straights, each `R·2π/HEADINGS` long (≈ 3 m at
R = 11.46 m), so every path it returns is flyable at v_max (|curvature| ≤ 1/R). Its goal is
the pose one turn radius before the arrival point on the target edge, on the final heading;
the last R metres are the straight final approach the corridor seed also flies. Near the goal
every expanded pose tries the analytic Dubins expansion (planner.dubins_words); the found path
is then shortcut with Dubins words wherever they are shorter and clear, which merges the
primitives into a few arcs and lines. The result is a planner.dubins.Seed, so it feeds the
optimal stage exactly like a corridor seed (its polyline becomes the triangle chain).

Why: the corridor + funnel seed follows one triangle chain and bends only at funnel apexes,
so it misses paths that loop back, hook round the target or need a turn the funnel does not
suggest, and it bars other aircraft's gates (they fly at other altitudes). This search sees
the whole free space.

Collision checks: one raster of the free space (`FreeGrid`, cells of `CELL_M`) holds, per
cell, a lower bound on the distance of any of its points to the offset keep-outs, the target
and the domain edge (a Euclidean distance transform of the cells lying wholly in free space,
less one cell diagonal). A move is clear when its samples, ≤ one cell apart along the path,
all have a bound ≥ `clearance_m` + half a cell: the swept path, not only its end points, keeps
`clearance_m`. The final straight into the target edge is checked exactly with shapely, and so
is the whole returned seed. Heuristic: max(Dubins length ignoring obstacles, a 16-connected
grid distance around obstacles scaled to stay below the true length) + R; both are lower
bounds, and `lower_bound_m` offers them, and the mesh's bottleneck bound, to the caller to skip
searches that cannot win. The heuristic is weighted by `WEIGHT` (paths within that factor of
the lattice's best; the shortcuts take most of it back) and the search runs in `PASSES` of
finer visited-table cells until one finds a path (coarse cells are fast and reach long
detours; fine ones the tight places). Deterministic: ties break by f, h, then creation order.

No path: when the start's reachable poses run out near it ("leaves the pocket at (x, y)");
when the goal pose flown backwards (a reversed path has the same curvature) runs out
("enters the final approach … at (x, y)"); else the nearest place the search reached.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString

from planner.dubins import SAMPLE_SPACING_M, Seed
from planner.dubins_words import dubins_length, dubins_paths, end_pose
from planner.path import Segment, polyline, poses_along

#: raster cell of the free-space grid [m]
CELL_M = 0.4
#: clearance every search path keeps from offset keep-outs, target and domain edge [m]
CLEARANCE_M = 0.3
#: heading lattice: moves turn by 2π/HEADINGS (the move length is R times that)
HEADINGS = 24
#: coarse cells (in raster cells) of the grid-distance heuristic
COARSE = 5
#: heuristic weight (> 1: weighted A*, paths within this factor of the lattice's best)
WEIGHT = 1.1
#: search passes: (state cell [m], expansions before the pass gives up)
PASSES = ((3.0, 60_000), (2.0, 100_000), (1.0, 80_000))
#: expansions of the backward flood from the goal pose (a boxed-in approach runs out first)
FLOOD_BUDGET = 30_000
#: analytic expansions are tried within this many turn radii of the goal pose
ANALYTIC_RANGE_R = 12.0
#: the 16-connected grid (king and knight moves) overestimates a straight length by at most
#: this factor (1 / cos of half the widest angle between its move directions)
_GRID_EXCESS = 1.0 / math.cos(math.atan(0.5) / 2)


@dataclass(frozen=True, eq=False)
class FreeGrid:
    """Clearance raster of a free space: origin_m lower-left corner [m], cell_m [m],
    clear_m (H, W) lower bound on the clearance of every point of each cell [m] (row = y),
    `free` the exact free space (prepared, grown 1 µm), `keepouts` for the clearance figure."""

    origin_m: tuple[float, float]
    cell_m: float
    clear_m: np.ndarray
    free: object
    keepouts: object
    _graph: object = field(repr=False)
    _coarse_shape: tuple[int, int] = field(repr=False)
    _distances: dict = field(default_factory=dict, repr=False)

    def ok_mask(self, clearance_m: float) -> np.ndarray:
        return self.clear_m >= clearance_m + self.cell_m / 2

    def cells(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column [cells] of points x, y [m], clipped to the (blocked) border."""
        h, w = self.clear_m.shape
        # minimum/maximum, not np.clip: the search calls this ~10⁴ times on a few points,
        # where np.clip's own overhead was 0.3 s of a city case's 1.8 s heuristic stage
        ix = np.minimum(np.maximum(((x - self.origin_m[0]) / self.cell_m).astype(np.int64), 0),
                        w - 1)
        iy = np.minimum(np.maximum(((y - self.origin_m[1]) / self.cell_m).astype(np.int64), 0),
                        h - 1)
        return iy, ix

    def distances_to(self, point_m) -> np.ndarray:
        """(Hc, Wc) lower bound of the obstacle-avoiding distance from each coarse cell to
        point_m [m] (inf where not connected)."""
        from scipy.sparse.csgraph import dijkstra

        hc, wc = self._coarse_shape
        iy, ix = self.cells(np.array([point_m[0]]), np.array([point_m[1]]))
        src = int(iy[0] // COARSE) * wc + int(ix[0] // COARSE)
        if src not in self._distances:
            d = dijkstra(self._graph, indices=src, directed=False)
            slack = 2 * math.sqrt(2) * COARSE * self.cell_m
            self._distances[src] = np.maximum(d.reshape(hc, wc) / _GRID_EXCESS - slack, 0.0)
        return self._distances[src]


def _centres_inside(poly, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """(len(ys), len(xs)) bool: cell centre (xs[c], ys[r]) [m] inside `poly` (polygon(s)),
    by an even-odd scanline fill of all its rings at once: a centre is inside when an odd
    number of edges cross its row left of it. The cost grows with the cells and the ring
    edges' row crossings, not with cells × holes as contains_xy's did (a 2 km map with 1905
    keep-outs: 25 M cells in 8.8 s that way)."""
    rings = shapely.get_rings(shapely.get_parts(poly))
    xy, ring = shapely.get_coordinates(rings, return_index=True)
    same = ring[1:] == ring[:-1]  # rings are closed: each such pair is an edge
    a, b = xy[:-1][same], xy[1:][same]
    lo, hi = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
    # the rows an edge crosses: lo <= ys[r] < hi (a vertex's row is counted once)
    first = np.searchsorted(ys, lo, side="left")
    count = np.searchsorted(ys, hi, side="left") - first
    edge = np.repeat(np.arange(len(a)), count)
    row = first[edge] + np.arange(len(edge)) - np.repeat(np.cumsum(count) - count, count)
    (ax, ay), (bx, by) = a[edge].T, b[edge].T
    x = ax + (ys[row] - ay) * (bx - ax) / (by - ay)
    toggle = np.zeros((len(ys), len(xs) + 1), dtype=np.uint8)
    np.bitwise_xor.at(toggle, (row, np.searchsorted(xs, x, side="right")), 1)
    return np.bitwise_xor.accumulate(toggle, axis=1)[:, :-1].astype(bool)


def _distances(mask: np.ndarray) -> np.ndarray:
    """ndimage.distance_transform_edt(mask) [cells], the same values, at half its cost: the
    feature transform's offsets squared in int32 (scipy squares them as float64 arrays
    built by np.indices: 1.2 s of 2.6 s on 25 M cells)."""
    from scipy import ndimage

    near = ndimage.distance_transform_edt(mask, return_distances=False, return_indices=True)
    dy = near[0] - np.arange(mask.shape[0], dtype=near.dtype)[:, None]
    dx = near[1] - np.arange(mask.shape[1], dtype=near.dtype)[None, :]
    dy *= dy
    dx *= dx
    dy += dx
    return np.sqrt(dy, dtype=np.float64)


def free_grid(free_space, keepouts, *, cell_m: float = CELL_M) -> FreeGrid:
    """Raster of `free_space` (shapely polygon(s) [m]: domain − offset keep-outs − target)."""
    from scipy import sparse

    x0, y0, x1, y1 = free_space.bounds
    x0, y0 = x0 - 2 * cell_m, y0 - 2 * cell_m
    w = math.ceil((x1 - x0) / cell_m) + 2
    h = math.ceil((y1 - y0) / cell_m) + 2
    xs = x0 + (np.arange(w) + 0.5) * cell_m
    ys = y0 + (np.arange(h) + 0.5) * cell_m
    inner = free_space.buffer(-cell_m * math.sqrt(0.5), quad_segs=4)
    whole = _centres_inside(inner, xs, ys)
    whole[[0, -1], :] = False
    whole[:, [0, -1]] = False
    # any obstacle point lies in a cell not wholly free, whose centre is ≤ ½ diagonal from it
    clear = _distances(whole) * cell_m - cell_m * math.sqrt(2)
    # coarse graph for the grid-distance heuristic: a coarse cell is open if any cell is
    hc, wc = math.ceil(h / COARSE), math.ceil(w / COARSE)
    pad = np.zeros((hc * COARSE, wc * COARSE), dtype=bool)
    pad[:h, :w] = clear > 0
    open_ = pad.reshape(hc, COARSE, wc, COARSE).any(axis=(1, 3))
    ids = np.arange(hc * wc).reshape(hc, wc)
    rows, cols, wts = [], [], []
    c = COARSE * cell_m
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1)):
        cost = c * math.hypot(dx, dy)
        # knight moves may cut corners: that only makes the distance lower
        a = open_[max(0, -dy):hc - max(0, dy), max(0, -dx):wc - max(0, dx)]
        b = open_[max(0, dy):, max(0, dx):][:a.shape[0], :a.shape[1]]
        ia = ids[max(0, -dy):hc - max(0, dy), max(0, -dx):wc - max(0, dx)]
        ib = ids[max(0, dy):, max(0, dx):][:a.shape[0], :a.shape[1]]
        both = a & b
        rows.append(ia[both])
        cols.append(ib[both])
        wts.append(np.full(int(both.sum()), cost))
    graph = sparse.coo_matrix((np.concatenate(wts), (np.concatenate(rows),
                                                     np.concatenate(cols))),
                              shape=(hc * wc, hc * wc)).tocsr()
    exact = free_space.buffer(1e-6, quad_segs=1)
    shapely.prepare(exact)
    return FreeGrid((x0, y0), cell_m, clear, exact, keepouts, graph, (hc, wc))


@dataclass(frozen=True, eq=False)
class SearchResult:
    """seed: the flyable path found, or None; why: one line when None (the place it is stuck
    in words); stuck_m: that place [m]; expansions: poses expanded."""

    aircraft_id: str
    seed: Seed | None
    why: str = ""
    stuck_m: tuple[float, float] | None = None
    expansions: int = 0


class _Checker:
    """Clearance test of sampled paths against one FreeGrid."""

    def __init__(self, grid: FreeGrid, clearance_m: float):
        self.grid = grid
        self.ok = grid.ok_mask(clearance_m)

    def points_ok(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.ok[self.grid.cells(x, y)]

    def segments_ok(self, segments) -> bool:
        lengths = [g.length_m for g in segments]
        n = [max(1, math.ceil(v / self.grid.cell_m)) for v in lengths]
        idx = np.repeat(np.arange(len(segments)), n)
        local = np.concatenate([np.arange(1, k + 1) * (v / k) for k, v in zip(n, lengths,
                                                                               strict=True)])
        p = poses_along(segments, idx, local)
        return bool(self.points_ok(p[:, 0], p[:, 1]).all())


def lower_bound_m(start_pose, arrival_pose, radius_m: float, *, mesh=None,
                  grid: FreeGrid | None = None) -> float:
    """A lower bound [m] on any flyable path from start_pose to arrival_pose (x, y, heading)
    ending on a straight of ≥ radius_m: Dubins length, with a mesh (planner.mesh.Mesh) its
    bottleneck bound round the obstacles, with a grid its grid distance round them."""
    goal = _goal_pose(arrival_pose, radius_m)
    lb = dubins_length(start_pose, goal, radius_m)
    if mesh is not None:
        lb = max(lb, mesh.distance_bound_m(start_pose[:2], goal[:2]))
    if grid is not None:
        iy, ix = grid.cells(np.array([start_pose[0]]), np.array([start_pose[1]]))
        lb = max(lb, float(grid.distances_to(goal[:2])[iy[0] // COARSE, ix[0] // COARSE]))
    return lb + radius_m


def _goal_pose(arrival_pose, radius_m: float) -> tuple[float, float, float]:
    xf, yf, hf = (float(v) for v in arrival_pose)
    return xf - radius_m * math.cos(hf), yf - radius_m * math.sin(hf), hf


def find_path(grid: FreeGrid, aircraft_id: str, start_pose, arrival_pose, *, radius_m: float,
              v_max_m_s: float, clearance_m: float = CLEARANCE_M, headings: int = HEADINGS,
              passes=PASSES, edge_name: str = "its target edge", first_turn: int = 0,
              approach_m: float | None = None) -> SearchResult:
    """Shortest flyable path the search finds from start_pose to arrival_pose (x [m], y [m],
    heading [rad]), ending on a straight of approach_m (default one turn radius), as a Seed;
    or why there is none.
    passes: (state cell [m], expansion budget) per pass, tried in order until one finds a
    path (coarse cells are fast; fine cells find the tight places). first_turn: +1 (left) or
    −1 (right): the path starts with an arc that way (an aircraft leaving an orbit still
    turns its way); 0: any."""
    xf, yf, hf = (float(v) for v in arrival_pose)
    approach = radius_m if approach_m is None else approach_m
    goal = _goal_pose(arrival_pose, approach)
    final = Segment(goal[:2], hf, approach, 0.0)
    pts, _ = polyline([final], SAMPLE_SPACING_M)
    pts[-1] = xf, yf
    if not grid.free.covers(LineString(pts)):
        return SearchResult(aircraft_id, None, f"the straight final approach of "
                            f"{radius_m:.2f} m to {edge_name} is blocked", (goal[0], goal[1]))
    check = _Checker(grid, clearance_m)
    search = _Search(grid, start_pose, goal, radius_m, check, headings, first_turn)
    for n, (cell_m, budget) in enumerate(passes):
        if n < 2 and not search.exhausted:
            # can anything reach the goal pose at all? Fly the approach backwards (a path
            # reversed is a path of the same curvature); if that flood is boxed in, nothing
            # from outside gets there. A short flood first, the full one before the long
            # passes.
            back = _Search(grid, (goal[0], goal[1], goal[2] + math.pi), goal, radius_m, check,
                           headings)
            back.run(passes[-1][0], FLOOD_BUDGET // (10 if n == 0 else 1), flood=True)
            if back.exhausted:
                return SearchResult(aircraft_id, None, f"no path of turn radius "
                                    f"{radius_m:.2f} m enters the final approach to "
                                    f"{edge_name} at {_place(goal)}", (goal[0], goal[1]),
                                    search.expansions + back.expansions)
        found = search.run(cell_m, budget)
        if found is not None:
            chain, tail = found
            segs = _shortcut(chain, tail, goal, search.step, search.check, radius_m,
                             first_turn)
            return _seed(aircraft_id, segs, final, (xf, yf), grid, radius_m, v_max_m_s,
                         search.expansions)
    return _failure(aircraft_id, search, radius_m, edge_name, (xf, yf))


class _Search:
    """Hybrid A* state for one aircraft: moves, heuristic, and what the last pass reached."""

    def __init__(self, grid: FreeGrid, start_pose, goal, radius_m, check, headings,
                 first_turn=0):
        self.grid, self.goal, self.radius, self.check = grid, goal, radius_m, check
        self.start = tuple(float(v) for v in start_pose)
        self.headings = headings
        self.first_turn = first_turn
        self.dh = 2 * math.pi / headings
        self.step = radius_m * self.dh
        self.moves = _moves(grid.cell_m, radius_m, headings, self.start[2])
        self._hgrid = None
        self.expansions = 0
        self.nearest: tuple = (math.inf, self.start[:2])
        self.reach = 0.0
        self.exhausted = False

    @property
    def hgrid(self) -> np.ndarray:
        if self._hgrid is None:
            self._hgrid = self.grid.distances_to(self.goal[:2])
        return self._hgrid

    def grid_h(self, x, y) -> float:
        cw, (hc, wc) = self.grid.cell_m * COARSE, self.hgrid.shape
        ox, oy = self.grid.origin_m
        return float(self.hgrid[min(max(int((y - oy) // cw), 0), hc - 1),
                                min(max(int((x - ox) // cw), 0), wc - 1)])

    def h_of(self, x, y, h) -> float:
        hg = self.grid_h(x, y)
        return max(dubins_length((x, y, h), self.goal, self.radius), hg) if hg < math.inf \
            else hg

    def run(self, cell_m: float, budget: int, *, flood: bool = False):
        """One weighted-A* pass with state cells of cell_m [m]: (poses of the path, analytic
        tail segments) or None. flood: no goal, no heuristic — only whether the reachable
        poses run out within the budget (`exhausted`)."""
        x0, y0, h0 = self.start
        goal, radius, headings, dh, step = self.goal, self.radius, self.headings, self.dh, \
            self.step
        nodes = [(x0, y0, 0, 0.0, -1)]  # x, y, heading steps k (h = h0 + k·dh), g, parent
        h_of = (lambda x, y, h: 0.0) if flood else self.h_of
        h_start = h_of(x0, y0, h0)
        heap = [(WEIGHT * (h_start + radius), h_start, 0)]
        best_g = {(round(x0 / cell_m), round(y0 / cell_m), 0): 0.0}
        best_cost, best_tail, best_node = math.inf, None, -1
        expansions = 0
        rng = ANALYTIC_RANGE_R * radius
        while heap:
            f, _, i = heapq.heappop(heap)
            if f >= best_cost - 1e-9 or expansions >= budget:
                break
            x, y, k, g, _ = nodes[i]
            if g > best_g.get((round(x / cell_m), round(y / cell_m), k % headings),
                              math.inf) + 1e-9:
                continue
            expansions += 1
            h = h0 + k * dh
            self.nearest = min(self.nearest, (math.hypot(goal[0] - x, goal[1] - y), (x, y)))
            self.reach = max(self.reach, math.hypot(x - x0, y - y0))
            if not flood and math.hypot(goal[0] - x, goal[1] - y) <= rng and (
                    i or not self.first_turn):
                hg = self.grid_h(x, y) - 1e-6
                for length, segs in dubins_paths((x, y, h), goal, radius):
                    if g + length + radius >= best_cost:
                        break
                    if length >= hg and self.check.segments_ok(segs):  # shorter ones collide
                        best_cost, best_tail, best_node = g + length + radius, segs, i
                        break
            dx, dy, ex, ey, dk = self.moves[k % headings]
            ok = self.check.points_ok(x + dx, y + dy).reshape(3, -1).all(axis=1).tolist()
            for m in range(3):
                if not ok[m] or (i == 0 and self.first_turn and dk[m] != self.first_turn):
                    continue
                cx, cy, ck = x + ex[m], y + ey[m], k + dk[m]
                ng = g + step
                ckey = (round(cx / cell_m), round(cy / cell_m), ck % headings)
                if ng >= best_g.get(ckey, math.inf) - 1e-9:
                    continue
                hc = h_of(cx, cy, h0 + ck * dh)
                if hc == math.inf:
                    continue
                best_g[ckey] = ng
                nodes.append((cx, cy, ck, ng, i))
                heapq.heappush(heap, (ng + WEIGHT * (hc + radius), hc, len(nodes) - 1))
        self.expansions += expansions
        self.exhausted = not heap
        if best_tail is None:
            return None
        chain = [best_node]
        while nodes[chain[-1]][4] >= 0:
            chain.append(nodes[chain[-1]][4])
        return [(nodes[j][0], nodes[j][1], h0 + nodes[j][2] * dh) for j in chain[::-1]], \
            best_tail


def _moves(cell_m: float, radius_m: float, headings: int, h0: float):
    """Per heading bin b (heading h0 + b·2π/headings): sample offsets (3·n,) dx, dy [m] of
    the left/straight/right moves (≤ one cell apart, end included), their end offsets (3,)
    [m] and heading steps (3,)."""
    dh = 2 * math.pi / headings
    step = radius_m * dh
    n = max(2, math.ceil(step / cell_m))
    out = []
    for b in range(headings):
        h = h0 + b * dh
        seg = [Segment((0.0, 0.0), h, step, c / radius_m) for c in (1, 0, -1)]
        s = np.arange(1, n + 1) * (step / n)
        p = np.vstack([g.poses(s) for g in seg])
        out.append((p[:, 0], p[:, 1], p[n - 1::n, 0].tolist(), p[n - 1::n, 1].tolist(),
                    (1, 0, -1)))
    return out


def _shortcut(poses, tail, goal, step, check: _Checker, radius_m: float,
              first_turn: int = 0) -> list[Segment]:
    """The found path (poses a move apart, then the analytic tail to the goal pose) with
    every stretch replaced by the longest-reaching Dubins word that is shorter and clear (and,
    from the start, begins turning `first_turn`'s way when that is set)."""
    targets = [*poses, goal]
    arc = [j * step for j in range(len(poses))]
    arc.append(arc[-1] + sum(g.length_m for g in tail))
    segs: list[Segment] = []
    i = 0
    here = poses[0]
    last = len(targets) - 1
    while i < last:
        taken = False
        for j in range(last, i + 1, -1):
            for length, words in dubins_paths(here, targets[j], radius_m):
                if length >= arc[j] - arc[i] - 1e-9:
                    break
                if i == 0 and first_turn and words[0].curvature_1_m * first_turn <= 0:
                    continue
                if check.segments_ok(words):
                    segs += words
                    i, taken = j, True
                    break
            if taken:
                break
        if not taken:  # the original move (or tail) from pose i
            if i + 1 == last:
                segs += tail
            else:
                turn = round((targets[i + 1][2] - targets[i][2]) / (step / radius_m))
                segs.append(Segment(here[:2], here[2], step, turn / radius_m))
            i += 1
        g = segs[-1]
        here = end_pose(*g.start_m, g.start_heading_rad, g.length_m, g.curvature_1_m)
    return segs


def _seed(aircraft_id, segs, final, arrival, grid: FreeGrid, radius_m, v_max_m_s,
          expansions) -> SearchResult:
    """Merged, re-chained segments plus the final straight, verified exactly, as a Seed."""
    merged: list[list] = []
    for g in [*segs, final]:
        if merged and abs(merged[-1][2] - g.curvature_1_m) < 1e-12 and (
                g.curvature_1_m != 0 or abs(math.remainder(
                    merged[-1][1] - g.start_heading_rad, 2 * math.pi)) < 1e-9):
            merged[-1][0] += g.length_m
        else:
            merged.append([g.length_m, g.start_heading_rad, g.curvature_1_m])
    first = segs[0] if segs else final
    x, y, h = (*first.start_m, first.start_heading_rad)
    out = []
    for length, _, k in merged:
        out.append(Segment((x, y), h, length, k))
        x, y, h = end_pose(x, y, h, length, k)
    pts, _ = polyline(out, SAMPLE_SPACING_M)
    pts[-1] = arrival
    line = LineString(pts)
    if math.dist((x, y), arrival) > 1e-6 or not grid.free.covers(line):
        return SearchResult(aircraft_id, None, "the search path failed its exact check",
                            (x, y), expansions)
    length = float(sum(g.length_m for g in out))
    keep = grid.keepouts
    clearance = float(shapely.distance(line, keep)) if not keep.is_empty else math.inf
    seed = Seed(aircraft_id, tuple(out), radius_m, length, length / v_max_m_s, clearance,
                np.zeros((0, 2)), "search")
    return SearchResult(aircraft_id, seed, expansions=expansions)


def _place(p) -> str:
    """(x, y) [m] as whole metres, no '-0'."""
    return f"({round(p[0])}, {round(p[1])})"


def _failure(aircraft_id, search: _Search, radius_m, edge_name, arrival) -> SearchResult:
    r = f"{radius_m:.2f}"
    start = search.start[:2]
    if search.exhausted and search.reach < 4 * radius_m:
        return SearchResult(aircraft_id, None, f"no path of turn radius {r} m leaves the "
                            f"pocket at {_place(start)}", start,
                            search.expansions)
    p = search.nearest[1]
    d = math.dist(p, arrival)
    gave_up = "" if search.exhausted else f" (search stopped after {search.expansions} poses)"
    return SearchResult(aircraft_id, None, f"no path of turn radius {r} m reaches {edge_name}"
                        f": it gets no nearer than {d:.0f} m, at {_place(p)}"
                        f"{gave_up}", p, search.expansions)
