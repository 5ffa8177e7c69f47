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
from typing import NamedTuple

import numpy as np
import shapely
from shapely.geometry import LineString

from planner.funnel import FunnelWalk
from planner.mesh import barycentric
from planner.path import Segment, polyline, poses_along, sample_segments

#: spacing of seed samples [m]; the plan file promises ≤ 1 m.
SAMPLE_SPACING_M = 0.5


@dataclass(frozen=True, eq=False)
class Seed:
    """A path of lines and arcs (|curvature| ≤ 1/turn_radius_m) from start pose to final pose.

    length_m: path length [m]; time_s: flight time at v_max [s]; min_clearance_m: smallest
    distance to any offset keep-out [m]; apexes_m: (A, 2) funnel apexes that got a circle;
    source: "corridor" (built here) or "search" (planner.search).
    """

    aircraft_id: str
    segments: tuple[Segment, ...]
    turn_radius_m: float
    length_m: float
    time_s: float
    min_clearance_m: float
    apexes_m: np.ndarray
    source: str = "corridor"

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
        return poses_along(self.segments, *self._locate(s))

    def curvature_at(self, s) -> np.ndarray:
        """(N,) signed curvature [1/m] at arc lengths s [m] along the seed."""
        idx, _ = self._locate(np.clip(np.asarray(s, dtype=float), 0.0, self.length_m))
        return np.array([seg.curvature_1_m for seg in self.segments])[idx]


class _Circle(NamedTuple):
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


def _turns(start_heading: float, circles: list[_Circle], final_heading: float,
           final_len: float, radius: float, tangents: dict, *,
           max_apex_turn: float) -> tuple[float, list[tuple]] | int | None:
    """Plan of a chain of arcs on each circle joined by tangents, then the final straight of
    final_len [m]: its length [m] and per circle (turn [rad], outgoing heading [rad], tangent
    length [m]) — no positions yet, so that chains longer than the best seed cost little.

    Returns the plan; or the index of an apex circle that would need a loop (its corner is
    not touched by the path: drop it and retry); or None when no tangent exists. `tangents`
    memoises _tangent per circle pair: the apex circles are shared by the four start/final
    circle choices and by most approach lengths.
    """
    steps = []
    h, length = start_heading, 0.0
    last = len(circles) - 1
    for i, c in enumerate(circles):
        if i < last:
            pair = (c, circles[i + 1])
            if pair not in tangents:
                tangents[pair] = _tangent(c, circles[i + 1], radius)
            if tangents[pair] is None:
                return None
            h_out, line_len = tangents[pair]
        else:
            h_out, line_len = final_heading, 0.0
        turn = _turn(c.direction, h, h_out)
        if 0 < i < last and turn > max_apex_turn:
            return i
        steps.append((turn, h_out, line_len))
        length += turn * radius  # summed segment by segment, in flight order
        length += line_len
        h += c.direction * turn
    return length + final_len, steps


def _chain(start_pose, circles: list[_Circle], steps: list[tuple], final_line: tuple,
           radius: float) -> list[Segment] | None:
    """The segments of a chain planned by _turns, ending with the final straight (pose, L);
    None when the chain misses the final pose."""
    (qx, qy, _), final_len = final_line
    segs: list[Segment] = []
    x, y, h = (float(v) for v in start_pose)
    for c, (turn, h_out, line_len) in zip(circles, steps, strict=True):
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
    xf, yf, hf = (float(v) for v in final_pose)
    ux, uy = math.cos(hf), math.sin(hf)
    step = approach_step_m or radius_m / 2
    first = radius_m if min_approach_m is None else min_approach_m
    coords = corridor.coords_m.tolist()
    walk = FunnelWalk(corridor, start_pose[:2])
    h0 = float(start_pose[2])
    tangents: dict = {}
    best = None
    for n in range(0, 256):
        L = first + n * step
        q = (xf - L * ux, yf - L * uy)
        k = _last_triangle_holding(coords, q)
        if k < 0:
            break
        funnel = walk.to(q, k)
        if best is not None and L + funnel.length_m >= best[0]:
            break
        apexes = _apex_circles(funnel.points_m, funnel.sides, radius_m, margin_m)
        options = []
        for ds in (1, -1):
            for df in (1, -1):
                circles = [_circle_at_pose(*start_pose, ds, radius_m), *apexes,
                           _circle_at_pose(q[0], q[1], hf, df, radius_m)]
                plan = _turns(h0, circles, hf, L, radius_m, tangents, max_apex_turn=math.pi)
                while isinstance(plan, int):
                    del circles[plan]
                    plan = _turns(h0, circles, hf, L, radius_m, tangents,
                                  max_apex_turn=math.pi)
                if plan is not None:
                    options.append((plan[0], ds, df, circles, plan[1]))
        for length, _, _, circles, steps in sorted(options, key=lambda o: o[:3]):
            if best is not None and length >= best[0]:
                break
            segs = _chain(start_pose, circles, steps, ((q[0], q[1], hf), L), radius_m)
            if not segs:
                continue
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


def _last_triangle_holding(coords: list, q: tuple[float, float]) -> int:
    """Largest corridor index whose triangle (coords: (K, 3, 2) lists [m]) holds point q [m];
    −1 if none."""
    for k in range(len(coords) - 1, -1, -1):
        if min(barycentric(coords[k], q)) >= -1e-9:
            return k
    return -1
