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

from planner.corridor import Corridor
from planner.dubins import Seed
from planner.schedule import Orbit
from salvo.scenario import Aircraft, Limits

#: default clearance kept from walls and vertices at the collocation points [m]
WALL_MARGIN_M = 0.3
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
class TransitProblem:
    """OCP 2: fly from `start` through the triangles in order to the arrival edge.

    triangles_m: (K, 3, 2) CCW vertices of each phase [m]; portal_opposite: (K−1, 2) vertex
    opposite the portal in phase k and in phase k+1; arrival_vertex: vertex of the last triangle
    opposite its edge on the target edge — the final position is anywhere on that edge (α = 0),
    with `final_heading_rad` fixed (unwrapped consistently with the seed). alpha_lo/alpha_hi:
    (K, 3) bounds on every weight (wall and vertex clearance). guess: the Dubins seed,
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
    guess: Seed
    guess_breaks_m: np.ndarray
    guess_heading_offset_rad: float
    guess_speed_m_s: float

    @property
    def phases(self) -> int:
        return len(self.triangles_m)


@dataclass(frozen=True)
class OrbitProblem:
    """OCP 1: `count` circles of `radius_m` about `center_m` in `time_s`, from and back to
    `start` (θ̇ = ±v/r on the circle), minimising ∫ a² dt. sign: +1 ccw, −1 cw."""

    aircraft_id: str
    center_m: tuple[float, float]
    radius_m: float
    sign: int
    count: int
    time_s: float
    start: State
    limits: Limits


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
    area2 = abs(np.cross(tri_m[1] - tri_m[0], tri_m[2] - tri_m[0]))
    edges = np.linalg.norm(tri_m[[2, 0, 1]] - tri_m[[1, 2, 0]], axis=1)
    return area2 / edges


def transit_problem(aircraft: Aircraft, corridor: Corridor, seed: Seed, limits: Limits, *,
                    wall_margin_m: float = WALL_MARGIN_M) -> TransitProblem:
    """The transit OCP of one aircraft: its corridor, its seed as the guess, v_max as the
    guess speed. Raises ValueError when the corridor does not end on the aircraft's edge."""
    tris = np.asarray(corridor.coords_m, dtype=float)
    opposite = np.asarray(corridor.opposite, dtype=np.int64).reshape(-1, 2)
    arrival = _arrival_vertex(tris[-1], aircraft.edge_m)
    if arrival < 0:
        raise ValueError(f"{aircraft.id}: the corridor's last triangle has no edge on target "
                         f"edge {aircraft.target_edge}")
    start = State(*aircraft.start_m, aircraft.start_heading_rad, 0.0, aircraft.start_speed_m_s)
    lo, hi = _alpha_bounds(tris, opposite, arrival, wall_margin_m)
    lam0 = to_barycentric(tris[0], aircraft.start_m)
    lo[0] = np.minimum(lo[0], np.maximum(lam0 / 2, 0.0))
    hi[0] = np.maximum(hi[0], np.minimum((1 + lam0) / 2, 1.0))
    poses, s = seed.sample()
    offset = 2 * math.pi * round((aircraft.start_heading_rad - poses[0, 2]) / (2 * math.pi))
    end_heading = poses[-1, 2] + offset
    final = aircraft.final_heading_rad + 2 * math.pi * round(
        (end_heading - aircraft.final_heading_rad) / (2 * math.pi))
    return TransitProblem(
        aircraft_id=aircraft.id, triangles_m=tris, portal_opposite=opposite,
        arrival_vertex=arrival, start=start, final_heading_rad=final, limits=limits,
        alpha_lo=lo, alpha_hi=hi, guess=seed, guess_breaks_m=_phase_breaks(tris, opposite,
                                                                          poses[:, :2], s),
        guess_heading_offset_rad=offset, guess_speed_m_s=limits.v_max_m_s)


def orbit_problem(aircraft: Aircraft, orbit: Orbit, limits: Limits) -> OrbitProblem:
    """The orbit OCP for a scheduled orbit (count ≥ 1) starting at the aircraft's start pose."""
    if orbit.count < 1 or orbit.direction not in ("ccw", "cw"):
        raise ValueError(f"{aircraft.id}: no orbit to optimise ({orbit.count} circles, "
                         f"direction {orbit.direction!r})")
    sign = 1 if orbit.direction == "ccw" else -1
    v0 = aircraft.start_speed_m_s
    start = State(*aircraft.start_m, aircraft.start_heading_rad, sign * v0 / orbit.radius_m, v0)
    return OrbitProblem(aircraft.id, tuple(orbit.center_m), orbit.radius_m, sign, orbit.count,
                        orbit.time_s, start, limits)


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


def _alpha_bounds(tris: np.ndarray, opposite: np.ndarray, arrival: int,
                  margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3) weight bounds: ≥ margin from every edge that is not crossed (walls and edges to
    triangles outside the corridor), ≤ 1 − margin towards every vertex (all CDT vertices lie
    on walls). Margins are in metres, capped at MAX_MARGIN_FRACTION of the height."""
    k_count = len(tris)
    frac = np.array([np.minimum(margin_m / heights_m(t), MAX_MARGIN_FRACTION) for t in tris])
    lo, hi = frac.copy(), 1.0 - frac
    crossed = np.zeros((k_count, 3), dtype=bool)
    crossed[np.arange(k_count - 1), opposite[:, 0]] = True
    crossed[np.arange(1, k_count), opposite[:, 1]] = True
    crossed[-1, arrival] = True
    lo[crossed] = 0.0
    return lo, hi


def _phase_breaks(tris: np.ndarray, opposite: np.ndarray, xy: np.ndarray,
                  s: np.ndarray) -> np.ndarray:
    """Arc length (K+1,) where the guess path crosses each portal (first crossing after the
    previous one; equal split of the rest where a crossing is missing)."""
    k_count = len(tris)
    breaks = np.full(k_count + 1, np.nan)
    breaks[0], breaks[-1] = s[0], s[-1]
    j = 0
    for k in range(k_count - 1):
        lam = to_barycentric(tris[k], xy[j:])[:, opposite[k, 0]]
        out = np.flatnonzero(lam < 0)
        if len(out) == 0 or out[0] == 0:
            continue
        i = out[0]
        w = lam[i - 1] / (lam[i - 1] - lam[i])
        breaks[k + 1] = s[j + i - 1] + w * (s[j + i] - s[j + i - 1])
        j += i - 1
    missing = np.isnan(breaks)
    if missing.any():
        idx = np.arange(k_count + 1)
        breaks[missing] = np.interp(idx[missing], idx[~missing], breaks[~missing])
    return np.maximum.accumulate(breaks)
