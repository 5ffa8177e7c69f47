"""Classic Dubins paths between two poses (metres, radians): the six words LSL … LRL.

The shortest path of curvature ≤ 1/R between two poses in the plane, obstacles ignored, is one
of six words of arcs (L, R) and a straight (S) (Dubins 1957; the closed forms of Shkel &
Lumelsky 2001). `dubins_paths` returns every word that exists, shortest first, as chains of
planner.path.Segment; the curvature-constrained search (planner.search) uses the shortest
length as its admissible heuristic and the words as analytic expansions and shortcuts.
Every word is built by chaining segments from the start pose and kept only if it ends on the
goal pose (within 1e-6 R): a formula slip can never yield a path that misses its goal.
"""

from __future__ import annotations

import math

from planner.path import Segment

TWO_PI = 2.0 * math.pi


def _mod(a: float) -> float:
    return a % TWO_PI


def _words(alpha: float, beta: float, d: float) -> list[tuple[str, float, float, float]]:
    """(word, t, p, q) in units of R for the normalised problem: start (0, 0, alpha), goal
    (d, 0, beta); t, q turn angles [rad], p the straight [R] (or the middle turn for CCC)."""
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    cab = math.cos(alpha - beta)
    out = []
    tmp = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
    if tmp >= 0:
        th = math.atan2(cb - ca, d + sa - sb)
        out.append(("LSL", _mod(-alpha + th), math.sqrt(tmp), _mod(beta - th)))
    tmp = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
    if tmp >= 0:
        th = math.atan2(ca - cb, d - sa + sb)
        out.append(("RSR", _mod(alpha - th), math.sqrt(tmp), _mod(-beta + th)))
    tmp = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
    if tmp >= 0:
        p = math.sqrt(tmp)
        th = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out.append(("LSR", _mod(-alpha + th), p, _mod(-_mod(beta) + th)))
    tmp = d * d - 2 + 2 * cab - 2 * d * (sa + sb)
    if tmp >= 0:
        p = math.sqrt(tmp)
        th = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out.append(("RSL", _mod(alpha - th), p, _mod(beta - th)))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
    if abs(tmp) <= 1:
        p = _mod(TWO_PI - math.acos(tmp))
        t = _mod(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2)
        out.append(("RLR", t, p, _mod(alpha - beta - t + p)))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(tmp) <= 1:
        p = _mod(TWO_PI - math.acos(tmp))
        t = _mod(-alpha - math.atan2(ca - cb, d + sa - sb) + p / 2)
        out.append(("LRL", t, p, _mod(_mod(beta) - alpha - t + p)))
    return out


def _chain(start, word: str, params, radius: float) -> list[Segment]:
    x, y, h = start
    segs = []
    for letter, value in zip(word, params, strict=True):
        length = value * radius
        if length <= 1e-12:
            continue
        k = {"L": 1.0 / radius, "R": -1.0 / radius, "S": 0.0}[letter]
        segs.append(Segment((x, y), h, length, k))
        x, y, h = end_pose(x, y, h, length, k)
    return segs


def end_pose(x: float, y: float, h: float, length_m: float, curvature_1_m: float
             ) -> tuple[float, float, float]:
    """Pose at the end of a line or arc (scalar form of planner.path.Segment.end_pose)."""
    if curvature_1_m == 0:
        return x + length_m * math.cos(h), y + length_m * math.sin(h), h
    h1 = h + curvature_1_m * length_m
    return (x + (math.sin(h1) - math.sin(h)) / curvature_1_m,
            y - (math.cos(h1) - math.cos(h)) / curvature_1_m, h1)


def dubins_length(start, goal, radius_m: float) -> float:
    """Length [m] of the shortest Dubins path from pose start to pose goal (x, y, heading)."""
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    d = math.hypot(dx, dy) / radius_m
    th = math.atan2(dy, dx) if d > 1e-12 else 0.0
    alpha, beta = _mod(start[2] - th), _mod(goal[2] - th)
    words = _words(alpha, beta, d)
    return radius_m * min(t + p + q for _, t, p, q in words) if words else math.inf


def dubins_paths(start, goal, radius_m: float) -> list[tuple[float, list[Segment]]]:
    """Every Dubins word from pose start to pose goal (x [m], y [m], heading [rad]) that
    exists and reaches the goal: (length [m], segments), shortest first (ties by word)."""
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    d = math.hypot(dx, dy) / radius_m
    th = math.atan2(dy, dx) if d > 1e-12 else 0.0
    alpha, beta = _mod(start[2] - th), _mod(goal[2] - th)
    out = []
    for word, t, p, q in sorted(_words(alpha, beta, d), key=lambda w: (w[1] + w[2] + w[3],
                                                                       w[0])):
        segs = _chain((float(start[0]), float(start[1]), float(start[2])), word, (t, p, q),
                      radius_m)
        g = segs[-1] if segs else None
        x, y, h = end_pose(*g.start_m, g.start_heading_rad, g.length_m, g.curvature_1_m) \
            if g else start
        if math.hypot(x - goal[0], y - goal[1]) <= 1e-6 * radius_m and \
                math.cos(h - goal[2]) >= 1 - 1e-9:
            out.append((radius_m * (t + p + q), segs))
    return out
