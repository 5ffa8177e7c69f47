"""Dubins seed stage: minimum-turn-radius circles at the funnel apexes joined by tangents.

A circle of radius R = v_max/θ̇_max is placed at each apex of the funnel path so that it passes
`margin_m` outside the apex; the start pose leaves on a start circle (left or right); the
final pose is reached by a final circle and a straight final approach of length L along the
final heading (the gates narrow towards the target, so the approach must be straight). All
combinations (start side, final side, L) are ranked by length and the shortest one that stays
in free space (checked with shapely) is the seed. No path through a keep-out is ever returned:
if none fits, the result is None and the caller tries another corridor. Flight time at v_max.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString

from planner.path import Segment, polyline, sample_segments

#: spacing of seed samples [m]; the plan file promises ≤ 1 m.
SAMPLE_SPACING_M = 0.5


@dataclass(frozen=True, eq=False)
class Seed:
    """A path of lines and arcs (|curvature| ≤ 1/turn_radius_m) from start pose to final pose.

    length_m: path length [m]; time_s: flight time at v_max [s]; min_clearance_m: smallest
    distance to any offset keep-out [m]; apexes_m: (A, 2) funnel apexes that got a circle.
    """

    aircraft_id: str
    segments: tuple[Segment, ...]
    turn_radius_m: float
    length_m: float
    time_s: float
    min_clearance_m: float
    apexes_m: np.ndarray

    def sample(self, spacing_m: float = SAMPLE_SPACING_M) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) poses [x, y, heading_unwrapped] ≤ spacing_m apart and their arc length (N,)."""
        return sample_segments(self.segments, spacing_m)

    def polyline(self, arc_spacing_m: float = SAMPLE_SPACING_M
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Path vertices (N, 2) [m], lines unsampled, and their arc length (N,) [m]."""
        return polyline(self.segments, arc_spacing_m)

    def _locate(self, s: np.ndarray):
        ends = np.cumsum([seg.length_m for seg in self.segments])
        idx = np.clip(np.searchsorted(ends, s, side="left"), 0, len(self.segments) - 1)
        starts = ends - np.array([seg.length_m for seg in self.segments])
        return idx, s - starts[idx]

    def poses_at(self, s) -> np.ndarray:
        """(N, 3) poses at arc lengths s [m] along the seed."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length_m)
        idx, local = self._locate(s)
        out = np.empty((len(s), 3))
        for i in np.unique(idx):
            m = idx == i
            out[m] = self.segments[i].poses(local[m])
        return out

    def curvature_at(self, s) -> np.ndarray:
        """(N,) signed curvature [1/m] at arc lengths s [m]."""
        idx, _ = self._locate(np.clip(np.asarray(s, dtype=float), 0.0, self.length_m))
        return np.array([self.segments[i].curvature_1_m for i in idx])


@dataclass(frozen=True)
class _Circle:
    cx: float
    cy: float
    direction: int  # +1 ccw, −1 cw


def _circle_at_pose(x: float, y: float, h: float, direction: int, radius: float) -> _Circle:
    return _Circle(x - direction * radius * math.sin(h), y + direction * radius * math.cos(h),
                   direction)


def _point_on(c: _Circle, h: float, radius: float) -> tuple[float, float]:
    """Point of circle c where the heading (flying c's direction) is h."""
    return (c.cx + c.direction * radius * math.sin(h),
            c.cy - c.direction * radius * math.cos(h))


def _tangent(c0: _Circle, c1: _Circle, radius: float) -> tuple[float, float] | None:
    """Heading φ and length of the line leaving c0 and joining c1, both flown in their own
    direction; None when the circles are too close for that tangent."""
    dx, dy = c1.cx - c0.cx, c1.cy - c0.cy
    rho = math.hypot(dx, dy)
    c = (c0.direction - c1.direction) * radius
    if rho < abs(c) - 1e-12 or rho < 1e-12:
        return None
    ratio = max(-1.0, min(1.0, c / rho))
    return math.atan2(dy, dx) + math.asin(ratio), math.sqrt(max(rho * rho - c * c, 0.0))


def _turn(direction: int, h_in: float, h_out: float) -> float:
    """Heading change [rad] ≥ 0 flying from h_in to h_out in the given direction."""
    delta = (direction * (h_out - h_in)) % (2 * math.pi)
    return 0.0 if delta > 2 * math.pi - 1e-9 else delta


def _chain(start_pose, circles: list[_Circle], final_line: tuple, radius: float,
           max_apex_turn: float) -> list[Segment] | int | None:
    """Arcs on each circle joined by tangents, ending with the final straight (pose, L).

    Returns the segments; or the index of an apex circle that would need a loop (its corner
    is not touched by the path: drop it and retry); or None when no tangent exists.
    """
    (qx, qy, _), final_len = final_line
    segs: list[Segment] = []
    x, y, h = (float(v) for v in start_pose)
    last = len(circles) - 1
    for i, c in enumerate(circles):
        if i < last:
            tan = _tangent(c, circles[i + 1], radius)
            if tan is None:
                return None
            h_out, line_len = tan
        else:
            h_out, line_len = final_line[0][2], 0.0
        turn = _turn(c.direction, h, h_out)
        if 0 < i < last and turn > max_apex_turn:
            return i
        if turn > 0:
            segs.append(Segment((x, y), h, turn * radius, c.direction / radius))
        h += c.direction * turn
        x, y = _point_on(c, h_out, radius)
        if line_len > 0:
            segs.append(Segment((x, y), h, line_len, 0.0))
            x, y = x + line_len * math.cos(h), y + line_len * math.sin(h)
    if math.hypot(x - qx, y - qy) > 1e-6 * max(1.0, radius):
        return None
    if final_len > 0:
        segs.append(Segment((qx, qy), h, final_len, 0.0))
    return segs


def _apex_circles(funnel_points: np.ndarray, sides: np.ndarray, radius: float,
                  margin: float) -> list[_Circle]:
    """A circle of `radius` per funnel corner, passing `margin` outside the corner."""
    out = []
    pts = funnel_points.tolist()
    for j, side in enumerate(sides.tolist(), start=1):
        (ax, ay), (px, py), (bx, by) = pts[j - 1], pts[j], pts[j + 1]
        n_in = math.hypot(px - ax, py - ay) or 1e-12
        n_out = math.hypot(bx - px, by - py) or 1e-12
        ix, iy = (px - ax) / n_in, (py - ay) / n_in
        ox, oy = (bx - px) / n_out, (by - py) / n_out
        if abs(ix * oy - iy * ox) < 1e-9 and ix * ox + iy * oy > 0:
            continue  # collinear: no turn at this corner
        mx, my = ix + ox, iy + oy
        norm = math.hypot(mx, my)
        mx, my = (mx / norm, my / norm) if norm > 1e-9 else (-iy, ix)
        d = side * (radius - margin)
        out.append(_Circle(px - d * my, py + d * mx, int(side)))
    return out


def build_seed(aircraft_id: str, start_pose, final_pose, corridor, free_space, keepouts, *,
               radius_m: float, v_max_m_s: float, margin_m: float = 0.1,
               approach_step_m: float | None = None,
               min_approach_m: float | None = None) -> Seed | None:
    """Shortest collision-free Dubins-style seed through the corridor, or None.

    start_pose, final_pose: (x [m], y [m], heading [rad]); free_space: prepared shapely
    geometry the path must stay in; keepouts: offset keep-outs (for the clearance figure).
    Final-approach lengths L are tried in increasing order until L plus the funnel length to
    the approach's start (a lower bound on any seed through the corridor) cannot beat the best
    seed found. The final straight is at least min_approach_m long (default one turn radius):
    the aircraft settles on the arrival heading before it crosses the target edge.
    """
    from planner.funnel import string_pull

    xf, yf, hf = (float(v) for v in final_pose)
    ux, uy = math.cos(hf), math.sin(hf)
    step = approach_step_m or radius_m / 2
    first = radius_m if min_approach_m is None else min_approach_m
    coords = corridor.coords_m
    best = None
    for n in range(0, 256):
        L = first + n * step
        q = np.array([xf - L * ux, yf - L * uy])
        k = _last_triangle_holding(coords, q)
        if k < 0:
            break
        funnel = string_pull(_truncate(corridor, k), start_pose[:2], q)
        if best is not None and L + funnel.length_m >= best[0]:
            break
        apexes = _apex_circles(funnel.points_m, funnel.sides, radius_m, margin_m)
        options = []
        for ds in (1, -1):
            for df in (1, -1):
                circles = [_circle_at_pose(*start_pose, ds, radius_m), *apexes,
                           _circle_at_pose(q[0], q[1], hf, df, radius_m)]
                segs = _chain(start_pose, circles, ((q[0], q[1], hf), L), radius_m,
                              max_apex_turn=math.pi)
                while isinstance(segs, int):
                    del circles[segs]
                    segs = _chain(start_pose, circles, ((q[0], q[1], hf), L), radius_m,
                                  max_apex_turn=math.pi)
                if segs:
                    options.append((sum(g.length_m for g in segs), ds, df, segs))
        for length, _, _, segs in sorted(options, key=lambda o: o[:3]):
            if best is not None and length >= best[0]:
                break
            pts, _ = polyline(segs, SAMPLE_SPACING_M)
            pts[-1] = xf, yf  # the arrival point lies on the free-space boundary exactly
            line = LineString(pts)
            if free_space.covers(line):
                best = (length, segs, funnel, line)
                break
    if best is None:
        return None
    length, segs, funnel, line = best
    clearance = float(shapely.distance(line, keepouts)) if not keepouts.is_empty else math.inf
    return Seed(aircraft_id, tuple(segs), radius_m, float(length), float(length / v_max_m_s),
                clearance, funnel.points_m[1:-1].copy())


def _last_triangle_holding(coords: np.ndarray, q: np.ndarray) -> int:
    """Largest corridor index whose triangle (K, 3, 2) holds point q; −1 if none."""
    a, b, c = coords[:, 0], coords[:, 1], coords[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    l1 = ((q[0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (q[1] - a[:, 1])) / det
    l2 = ((b[:, 0] - a[:, 0]) * (q[1] - a[:, 1]) - (q[0] - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
    inside = np.flatnonzero((l1 >= -1e-9) & (l2 >= -1e-9) & (1 - l1 - l2 >= -1e-9))
    return int(inside[-1]) if len(inside) else -1


def _truncate(corridor, k: int):
    """The corridor's first k+1 triangles."""
    from dataclasses import replace

    return replace(corridor, triangles=corridor.triangles[:k + 1],
                   coords_m=corridor.coords_m[:k + 1], portals_m=corridor.portals_m[:k],
                   opposite=corridor.opposite[:k])
