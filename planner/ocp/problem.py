"""Problem records of the optimal-control stage, built from the heuristic plan (SI units).

A record says *what* is to be solved — geometry, boundary conditions, limits, initial guess —
and nothing about how it is transcribed (that is planner.ocp.collocation alone).

Barycentric convention: a point p in triangle (P0, P1, P2) has weights α = (α0, α1, α2),
Σα = 1, p = α0·P0 + α1·P1 + α2·P2 = P2 + E·(α0, α1) with E = [P0 − P2, P1 − P2]
(det E = twice the signed area, the paper's det T). α_i = 0 on the edge opposite vertex i.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from planner.corridor import Corridor, corridor_from_triangles
from planner.dubins import Seed
from planner.mesh import Mesh
from planner.schedule import Orbit
from salvo.history import StateHistory
from salvo.scenario import Aircraft, Limits

#: default clearance kept from walls and vertices at the collocation points [m]
WALL_MARGIN_M = 0.3
#: integration step of the seed tracker [s]
TRACK_DT_S = 0.1
#: largest margin as a fraction of a triangle's height (slivers keep some room to fly)
MAX_MARGIN_FRACTION = 0.2


@dataclass(frozen=True)
class State:
    """Boundary state: position [m], heading [rad, unwrapped], heading rate [rad/s], speed."""

    x_m: float
    y_m: float
    heading_rad: float
    heading_rate_rad_s: float
    speed_m_s: float


@dataclass(frozen=True, eq=False)
class Guess(StateHistory):
    """Initial guess: the state history (N,; heading unwrapped) with heading_rate_rad_s and
    speed_m_s, and breaks_s (K+1,), the time it enters each phase [s]."""

    heading_rate_rad_s: np.ndarray
    speed_m_s: np.ndarray
    breaks_s: np.ndarray
    source: str  # "seed" (the Dubins seed at v_max) or "tracked" (seed tracked under limits)


@dataclass(frozen=True, eq=False)
class TransitProblem:
    """OCP 2: fly from `start` through the triangles in order to the arrival edge.

    triangles_m: (K, 3, 2) CCW vertices of each phase [m]; portal_opposite: (K−1, 2) vertex
    opposite the portal in phase k and in phase k+1; arrival_vertex: vertex of the last triangle
    opposite its edge on the target edge — the final position is anywhere on that edge (α = 0),
    with `final_heading_rad` fixed (unwrapped consistently with the seed) and, where
    `straight_arrival`, no turn at the gate (θ̇ = 0: an autopilot tracking a path that crosses
    its gate in a full-rate turn lags it, and the crossing point moves with every gust).
    alpha_lo/alpha_hi: (K, 3) bounds on every weight (wall and vertex clearance);
    final_lo/final_hi: (3,) those of the final point, which keep it on the middle part of the
    target edge (`ARRIVAL_SPAN`).
    guess: the Dubins seed,
    guess_breaks_m (K+1,) its arc length at each phase boundary, flown at guess_speed_m_s.
    """

    aircraft_id: str
    triangles_m: np.ndarray
    portal_opposite: np.ndarray
    arrival_vertex: int
    start: State
    final_heading_rad: float
    limits: Limits
    alpha_lo: np.ndarray
    alpha_hi: np.ndarray
    final_lo: np.ndarray
    final_hi: np.ndarray
    guess: Guess
    corridor: Corridor
    #: θ̇ = 0 at the gate; False only where no straight arrival solves (`transit_leg`)
    straight_arrival: bool = True

    @property
    def phases(self) -> int:
        return len(self.triangles_m)


@dataclass(frozen=True)
class OrbitProblem:
    """OCP 1: `count` circles of `radius_m` about `center_m` in `time_s`, from and back to
    `start`'s pose (θ̇ = ±v/r on the circle), minimising ∫ a² dt; it leaves at `exit_speed_m_s`
    (None: the start speed). sign: +1 ccw, −1 cw."""

    aircraft_id: str
    center_m: tuple[float, float]
    radius_m: float
    sign: int
    count: int
    time_s: float
    start: State
    limits: Limits
    exit_speed_m_s: float | None = None


@dataclass(frozen=True)
class CartesianSpace:
    """The comparison formulation's free space (bench/ocp_compare.py): convex keep-out pieces,
    each a tuple of half-planes (nx, ny, b) with the piece = {p : n·p ≤ b}, and the domain box
    (xmin, ymin, xmax, ymax) [m]."""

    obstacles: tuple[tuple[tuple[float, float, float], ...], ...]
    box_m: tuple[float, float, float, float]


def cartesian_space(scenario, corridor: Corridor, *, near_m: float) -> CartesianSpace:
    """Keep-outs (and the target) within `near_m` of the corridor, split into triangles."""
    import shapely

    zone = corridor.polygon.buffer(near_m)
    pieces = []
    for poly in (*scenario.keepouts, scenario.target):
        if not poly.intersects(zone):
            continue
        for tri in shapely.get_parts(shapely.constrained_delaunay_triangles(poly)):
            pts = np.asarray(tri.exterior.coords)[:3]
            if (pts[1, 0] - pts[0, 0]) * (pts[2, 1] - pts[0, 1]) \
                    - (pts[1, 1] - pts[0, 1]) * (pts[2, 0] - pts[0, 0]) < 0:
                pts = pts[::-1]
            planes = []
            for a, b in zip(pts, np.roll(pts, -1, axis=0), strict=True):
                n = np.array([b[1] - a[1], a[0] - b[0]]) / np.hypot(*(b - a))
                planes.append((float(n[0]), float(n[1]), float(n @ a)))
            pieces.append(tuple(planes))
    return CartesianSpace(tuple(pieces), tuple(float(v) for v in scenario.domain.bounds))


def to_barycentric(tri_m: np.ndarray, p_m) -> np.ndarray:
    """Weights (..., 3) of points p (..., 2) [m] in triangle tri (3, 2) [m]."""
    e = np.column_stack([tri_m[0] - tri_m[2], tri_m[1] - tri_m[2]])
    ab = np.linalg.solve(e, (np.asarray(p_m, dtype=float) - tri_m[2]).reshape(-1, 2).T).T
    out = np.column_stack([ab, 1.0 - ab.sum(axis=1)])
    return out.reshape(*np.shape(p_m)[:-1], 3)


def to_cartesian(tri_m: np.ndarray, alpha) -> np.ndarray:
    """Points (..., 2) [m] of weights α (..., 3) in triangle tri (3, 2) [m]."""
    return np.asarray(alpha, dtype=float) @ tri_m


def heights_m(tri_m: np.ndarray) -> np.ndarray:
    """(3,) distance from each vertex to its opposite edge [m]."""
    (ux, uy), (wx, wy) = tri_m[1] - tri_m[0], tri_m[2] - tri_m[0]
    area2 = abs(ux * wy - uy * wx)
    edges = np.linalg.norm(tri_m[[2, 0, 1]] - tri_m[[1, 2, 0]], axis=1)
    return area2 / edges


def transit_problem(aircraft: Aircraft, corridor: Corridor, seed: Seed, limits: Limits, *,
                    mesh: Mesh | None = None, wall_margin_m: float = WALL_MARGIN_M,
                    start_heading_rate_rad_s: float = 0.0,
                    start_speed_m_s: float | None = None) -> TransitProblem:
    """The transit OCP of one aircraft. With `mesh`, the seed is first tracked under the real
    limits (planner.ocp.flyable): when that flyable path stays in free space, its triangles
    become the phases and it is the guess; otherwise the heuristic corridor with the seed at
    v_max. start_heading_rate_rad_s, start_speed_m_s: θ̇ and v at the start (±v/r and the
    orbit's exit speed when the aircraft leaves an orbit, so that both are continuous at the
    hand-over; speed None: the aircraft's start speed). Raises ValueError when the corridor does not
    end on the aircraft's edge."""
    start = State(*aircraft.start_m, aircraft.start_heading_rad, start_heading_rate_rad_s,
                  aircraft.start_speed_m_s if start_speed_m_s is None else start_speed_m_s)
    path = _seed_path(seed, aircraft, limits)
    if mesh is not None:
        tracked = track(seed, start, limits, mesh, corridor)
        if tracked is not None and tracked[1][-1] == corridor.triangles[-1]:
            path = tracked[0]
            corridor = corridor_from_triangles(mesh, aircraft.id, tracked[1])
    tris = np.asarray(corridor.coords_m, dtype=float)
    opposite = np.asarray(corridor.opposite, dtype=np.int64).reshape(-1, 2)
    arrival = _arrival_vertex(tris[-1], aircraft.edge_m)
    if arrival < 0:
        raise ValueError(f"{aircraft.id}: the corridor's last triangle has no edge on target "
                         f"edge {aircraft.target_edge}")
    walls = None if mesh is None else mesh.neighbors[corridor.triangles] < 0
    lo, hi = _alpha_bounds(tris, opposite, arrival, wall_margin_m, walls)
    final_lo, final_hi = _final_bounds(tris[-1], arrival, aircraft.edge_m, lo[-1], hi[-1])
    lam0 = to_barycentric(tris[0], aircraft.start_m)
    lo[0] = np.minimum(lo[0], np.maximum(lam0 / 2, 0.0))
    hi[0] = np.maximum(hi[0], np.minimum((1 + lam0) / 2, 1.0))
    final = aircraft.final_heading_rad + 2 * math.pi * round(
        (path.heading_rad[-1] - aircraft.final_heading_rad) / (2 * math.pi))
    guess = Guess(*(getattr(path, f) for f in _PATH_FIELDS),
                  breaks_s=_phase_breaks(tris, opposite, path), source=path.source)
    return TransitProblem(
        aircraft_id=aircraft.id, triangles_m=tris, portal_opposite=opposite,
        arrival_vertex=arrival, start=start, final_heading_rad=final, limits=limits,
        alpha_lo=lo, alpha_hi=hi, final_lo=final_lo, final_hi=final_hi, guess=guess,
        corridor=corridor)


_PATH_FIELDS = ("t_s", "x_m", "y_m", "heading_rad", "heading_rate_rad_s", "speed_m_s")


def _seed_path(seed: Seed, aircraft: Aircraft, limits: Limits) -> Guess:
    """The Dubins seed flown at v_max, heading unwrapped from the start heading (no breaks)."""
    poses, s = seed.sample()
    offset = 2 * math.pi * round((aircraft.start_heading_rad - poses[0, 2]) / (2 * math.pi))
    v = limits.v_max_m_s
    rate = np.clip(v * seed.curvature_at(s), -limits.heading_rate_max_rad_s,
                   limits.heading_rate_max_rad_s)
    return Guess(s / v, poses[:, 0], poses[:, 1], poses[:, 2] + offset, rate,
                 np.full(len(s), v), np.zeros(0), "seed")


#: a guess this far outside a triangle it crosses back into is taken to stay in it (its
#: samples are moved onto the triangle) [m]: paper_strike A2's seed runs along an edge 0.22
#: and 0.31 m across it; corpus_04's orbit exit arc leaves its triangle by 1.05 m for 17 m,
#: and needs that excursion's phase
GRAZE_M = 0.5


def track(seed: Seed, start: State, limits: Limits, mesh: Mesh, corridor: Corridor, *,
          dt_s: float = TRACK_DT_S, preview_s: float = 1.5) -> tuple[Guess, list[int]] | None:
    """Fly the seed under the real limits (θ̇, γ, a, v) from `start`.

    The Dubins seed turns instantly; a flyable path starting with θ̇ = 0 swings wider, often
    through triangles the seed never touches. Path following: the seed's curvature as
    feed-forward, plus a heading error (towards the seed, cross-track / R) closed along the
    γ_max braking curve; slow (v_min) where the seed turns within `preview_s`.

    Tracking stops once the path has settled back on the seed inside the heuristic corridor;
    from there on the seed (at v_max) is kept, with the triangles it crosses. Returns
    the spliced path (no breaks) and its triangle chain (mesh walk: the triangles in the order
    crossed, a triangle re-entered is a new phase), or None when the tracked part leaves the
    free space."""
    poses, s = seed.sample(0.25)
    kappa = seed.curvature_at(s)
    lim = limits
    look = lim.min_turn_radius_m
    x, y, th, om, v = (start.x_m, start.y_m, start.heading_rad, start.heading_rate_rad_s,
                       start.speed_m_s)
    offset = 2 * math.pi * round((th - poses[0, 2]) / (2 * math.pi))
    tri = mesh.locate((x, y), th)
    if tri < 0:
        return None
    rows, i, tail_from = [(0.0, x, y, th, om, v)], 0, None
    visits: list[tuple[int, list[int]]] = [(tri, [0])]  # triangles crossed, their samples

    def reach(p) -> bool:  # the next sample p: the triangles crossed to it (False: left)
        crossed = _walk(mesh, visits[-1][0], p)
        if crossed is None:
            return False
        visits.extend((int(t), []) for t in crossed)
        visits[-1][1].append(len(rows) - 1)
        return True

    in_corridor = {int(t) for t in corridor.triangles}
    # scalar loop on Python floats (numpy scalars cost a few µs an operation); same values
    px, py = np.ascontiguousarray(poses[:, 0]), np.ascontiguousarray(poses[:, 1])
    pose_rows, kappa_l = poses.tolist(), kappa.tolist()
    bends = np.flatnonzero(kappa)  # the samples on an arc
    rate_max, g_max, a_max = (lim.heading_rate_max_rad_s, lim.gamma_max_rad_s2,
                              lim.accel_max_m_s2)
    for step in range(1, int((3 * seed.time_s + 30.0) / dt_s)):
        i += int(np.argmin((px[i:i + 400] - x) ** 2 + (py[i:i + 400] - y) ** 2))
        if i >= len(s) - 1:
            break
        ahead = min(int(np.searchsorted(s, s[i] + v * preview_s)), len(s) - 1)
        pxi, pyi, phi = pose_rows[i]
        h_ref = phi + offset
        cross = -math.sin(h_ref) * (pxi - x) + math.cos(h_ref) * (pyi - y)
        err = h_ref + math.atan(cross / look) - th
        # braking curve: the turn rate from which the heading error closes under γ_max
        brake = math.copysign(math.sqrt(g_max * abs(err)), err)
        om_d = _clip(v * kappa_l[i] + brake, -rate_max, rate_max)
        g = _clip((om_d - om) / 0.2, -g_max, g_max)
        next_bend = int(np.searchsorted(bends, i))
        turning = (next_bend < len(bends) and bends[next_bend] <= ahead) or abs(err) > 0.2
        v_d = lim.v_min_m_s if turning else lim.v_max_m_s
        a = _clip((v_d - v) / 1.0, -a_max, a_max)
        om = _clip(om + g * dt_s, -rate_max, rate_max)
        v = _clip(v + a * dt_s, lim.v_min_m_s, lim.v_max_m_s)
        th += om * dt_s
        x += v * math.cos(th) * dt_s
        y += v * math.sin(th) * dt_s
        rows.append((step * dt_s, x, y, th, om, v))
        if not reach((x, y)):
            return None
        tri = visits[-1][0]
        settled = abs(cross) < 0.3 and abs(err) < 0.05 and abs(om - v * kappa_l[i]) < 0.02
        if settled and step * dt_s > 1.0 and tri in in_corridor:
            rest = s >= s[i]
            t_rest = step * dt_s + (s[rest] - s[i]) / lim.v_max_m_s
            tail = np.column_stack([t_rest, poses[rest, :2], poses[rest, 2] + offset,
                                    lim.v_max_m_s * kappa[rest],
                                    np.full(rest.sum(), lim.v_max_m_s)])
            # the seed need not keep to its corridor's triangles (its arcs are checked against
            # the keep-outs only): the chain is the one the spliced path crosses
            tail_from = len(visits) - 1  # the visit the tail starts in
            for row in tail[1:].tolist():
                rows.append(tuple(row))
                if not reach(row[1:3]):
                    return None
            break
    arr = np.array(rows)
    chain = [t for t, _ in visits[:tail_from]]
    if tail_from is not None:
        chain += _without_grazes(mesh, arr, visits[tail_from:])
    return Guess(*arr.T, breaks_s=np.zeros(0), source="tracked"), chain


def _without_grazes(mesh: Mesh, arr: np.ndarray, visits: list) -> list[int]:
    """The triangle chain of the seed tail's visits (triangle, indices of its samples in
    arr), where the seed runs along a shared edge and crosses it back and forth (X, Y, X with
    Y's samples within GRAZE_M of X): it stays in X, as each re-crossing would be a phase of
    its own, nearly empty (paper_strike A2: 31 phases for 29 took IPOPT 298 iterations for
    24). The tracked start keeps every phase (merged there too, bench city_07's lead no
    longer solved from straight flight)."""
    runs = [(t, list(idx)) for t, idx in visits]
    k = 1
    while k < len(runs) - 1:
        (before, _), (_, idx), (after, later) = runs[k - 1], runs[k], runs[k + 1]
        if before == after:
            depth = float(shapely.distance(shapely.Polygon(mesh.coords[before]),
                                           shapely.points(arr[idx, 1:3])).max(initial=0.0))
            if depth <= GRAZE_M:
                runs[k - 1][1].extend(idx + later)
                del runs[k:k + 2]
                k = max(1, k - 1)
                continue
        k += 1
    return [t for t, _ in runs]


def _walk(mesh: Mesh, tri: int, p) -> list[int] | None:
    """The triangles crossed walking from `tri` across edges to the one holding p, in order
    (each adjacent to the one before; empty when p is in `tri`; None: left the mesh)."""
    crossed: list[int] = []
    coords, neighbors = mesh.lists
    p0, p1 = float(p[0]), float(p[1])
    for _ in range(len(coords)):
        (a0, a1), (b0, b1), (c0, c1) = coords[tri]
        det = (a0 - c0) * (b1 - c1) - (b0 - c0) * (a1 - c1)
        l0 = ((b1 - c1) * (p0 - c0) - (b0 - c0) * (p1 - c1)) / det
        l1 = ((a0 - c0) * (p1 - c1) - (a1 - c1) * (p0 - c0)) / det
        l2 = 1.0 - l0 - l1
        k = 0 if l0 <= l1 and l0 <= l2 else 1 if l1 <= l2 else 2  # the first smallest
        if (l0, l1, l2)[k] >= -1e-12:
            return crossed
        tri = neighbors[tri][k]
        if tri < 0:
            return None
        crossed.append(tri)
    return None


def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip of one float (bounds nonzero), without numpy's per-call cost."""
    return lo if x < lo else hi if x > hi else x


def orbit_problem(aircraft: Aircraft, orbit: Orbit, limits: Limits, *,
                  exit_speed_m_s: float | None = None) -> OrbitProblem:
    """The orbit OCP for a scheduled orbit (count ≥ 1) starting at the aircraft's start pose,
    left at `exit_speed_m_s` [m/s] (None: the start speed)."""
    if orbit.count < 1 or orbit.direction not in ("ccw", "cw"):
        raise ValueError(f"{aircraft.id}: no orbit to optimise ({orbit.count} circles, "
                         f"direction {orbit.direction!r})")
    sign = 1 if orbit.direction == "ccw" else -1
    v0 = aircraft.start_speed_m_s
    start = State(*aircraft.start_m, aircraft.start_heading_rad, sign * v0 / orbit.radius_m, v0)
    return OrbitProblem(aircraft.id, tuple(orbit.center_m), orbit.radius_m, sign, orbit.count,
                        orbit.time_s, start, limits, exit_speed_m_s)


def _arrival_vertex(tri: np.ndarray, edge_m) -> int:
    """Vertex of `tri` opposite its edge lying on the target edge segment; −1 if none."""
    a, b = (np.asarray(p, dtype=float) for p in edge_m)
    d = b - a
    scale = max(float(np.linalg.norm(d)), 1.0)
    for k in range(3):
        pts = tri[[(k + 1) % 3, (k + 2) % 3]]
        rel = pts - a
        off = np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]) / np.linalg.norm(d)
        u = rel @ d / (d @ d)
        if np.all(off < 1e-6 * scale) and np.all((u > -1e-9) & (u < 1 + 1e-9)):
            return k
    return -1


#: the arrival point lies within this part of its target edge (fractions of its length from
#: the first vertex): an aircraft that arrives a little off the planned point still crosses
#: its own edge, not the corner next to it
ARRIVAL_SPAN = (0.25, 0.75)


def _final_bounds(tri: np.ndarray, arrival: int, edge_m, lo: np.ndarray,
                  hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weight bounds (3,) of the final point in the last triangle `tri`: on its edge opposite
    `arrival` (weight 0) and inside `ARRIVAL_SPAN` of the target edge, where that part of the
    edge meets the triangle's (else only the phase bounds `lo`, `hi`)."""
    a, b = (np.asarray(p, dtype=float) for p in edge_m)
    d = b - a
    i, j = (arrival + 1) % 3, (arrival + 2) % 3
    ui, uj = ((tri[k] - a) @ d / (d @ d) for k in (i, j))
    f_lo, f_hi = lo.copy(), hi.copy()
    f_lo[arrival] = f_hi[arrival] = 0.0
    if abs(uj - ui) < 1e-12:
        return f_lo, f_hi
    # u = ui + w_j (uj − ui) along the triangle's edge, with w_i = 1 − w_j
    w = sorted((s - ui) / (uj - ui) for s in ARRIVAL_SPAN)
    wj_lo, wj_hi = max(w[0], lo[j], 1.0 - hi[i], 0.0), min(w[1], hi[j], 1.0 - lo[i], 1.0)
    if wj_lo > wj_hi:
        return f_lo, f_hi
    f_lo[j], f_hi[j] = wj_lo, wj_hi
    f_lo[i], f_hi[i] = 1.0 - wj_hi, 1.0 - wj_lo
    return f_lo, f_hi


def _alpha_bounds(tris: np.ndarray, opposite: np.ndarray, arrival: int, margin_m: float,
                  walls: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3) weight bounds: ≥ margin from every edge that is not crossed (walls and edges to
    triangles outside the corridor), ≤ 1 − margin towards every vertex (all CDT vertices lie
    on walls). Margins are in metres, capped at MAX_MARGIN_FRACTION of the height.

    walls: (K, 3) edge k of triangle k lies on the free space's boundary. Given, a margin_m
    above WALL_MARGIN_M (the tracking margin's share) is kept from walls only, and from a
    vertex at most 2 margin_m along the triangle's edges: the weight region a vertex bound
    cuts off is the triangle shrunk towards the vertex, which in a sliver runs far along the
    long edges (one 20 × 295 m sliver would bar 30 m of its portal for a 2 m margin)."""
    k_count = len(tris)
    heights = np.array([heights_m(t) for t in tris])
    frac = np.minimum(margin_m / heights, MAX_MARGIN_FRACTION)
    lo, hi = frac.copy(), 1.0 - frac
    if walls is not None and margin_m > WALL_MARGIN_M:
        base = np.minimum(WALL_MARGIN_M / heights, MAX_MARGIN_FRACTION)
        edges = np.linalg.norm(tris[:, [2, 0, 1]] - tris[:, [1, 2, 0]], axis=2)  # opposite k
        longest = np.maximum(np.roll(edges, -1, axis=1), np.roll(edges, 1, axis=1))
        lo = np.where(walls, frac, base)
        hi = 1.0 - np.maximum(base, np.minimum(2 * margin_m / longest, frac))
    crossed = np.zeros((k_count, 3), dtype=bool)
    crossed[np.arange(k_count - 1), opposite[:, 0]] = True
    crossed[np.arange(1, k_count), opposite[:, 1]] = True
    crossed[-1, arrival] = True
    lo[crossed] = 0.0
    return lo, hi


def _phase_breaks(tris: np.ndarray, opposite: np.ndarray, path: Guess) -> np.ndarray:
    """Time (K+1,) at which the guess path crosses each portal (first crossing after the
    previous one; a missing crossing is interpolated)."""
    k_count = len(tris)
    xy, t = np.column_stack([path.x_m, path.y_m]), path.t_s
    breaks = np.full(k_count + 1, np.nan)
    breaks[0], breaks[-1] = t[0], t[-1]
    j = 0
    for k in range(k_count - 1):
        lam = to_barycentric(tris[k], xy[j:])[:, opposite[k, 0]]
        out = np.flatnonzero(lam < 0)
        if len(out) == 0 or out[0] == 0:
            continue
        i = out[0]
        w = lam[i - 1] / (lam[i - 1] - lam[i])
        breaks[k + 1] = t[j + i - 1] + w * (t[j + i] - t[j + i - 1])
        j += i - 1
    missing = np.isnan(breaks)
    if missing.any():
        idx = np.arange(k_count + 1)
        breaks[missing] = np.interp(idx[missing], idx[~missing], breaks[~missing])
    return np.maximum.accumulate(breaks)
