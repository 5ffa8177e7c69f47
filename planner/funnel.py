"""Funnel stage: the shortest path through a corridor (string pulling).

Mononen's "simple stupid funnel" form of the Lee–Preparata funnel algorithm: walk the portals
keeping a left and a right chain; when one side crosses the other, the crossed apex is a corner
of the shortest path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.corridor import Corridor


@dataclass(frozen=True, eq=False)
class Funnel:
    """Shortest path through a corridor: points (P, 2) [m] from start to goal, and for each
    interior point the side it bends around: +1 left (a left turn), −1 right."""

    points_m: np.ndarray
    sides: np.ndarray

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.points_m, axis=0), axis=1).sum())


def _area2(a, b, c) -> float:
    """Twice the signed area of a, b, c (positive = counter-clockwise)."""
    return (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])


def portal_sides(corridor: Corridor) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) endpoints (K−1, 2) of each portal as seen flying along the corridor."""
    coords = corridor.coords_m
    k0 = corridor.opposite[:, 0]
    idx = np.arange(len(k0))
    right = coords[idx, (k0 + 1) % 3]
    left = coords[idx, (k0 + 2) % 3]
    return left, right


def string_pull(corridor: Corridor, start_m, goal_m) -> Funnel:
    """Shortest path from start_m to goal_m [m] through the corridor's portals."""
    start = np.asarray(start_m, dtype=float)
    goal = np.asarray(goal_m, dtype=float)
    left, right = portal_sides(corridor)
    lefts = [start, *left, goal]
    rights = [start, *right, goal]
    points, sides = [start], [0]
    apex, li, ri = start, 0, 0
    pl, pr = start, start
    i = 1
    while i < len(lefts):
        nl, nr = lefts[i], rights[i]
        # tighten the right side
        if _area2(apex, pr, nr) >= 0.0:
            if np.array_equal(apex, pr) or _area2(apex, pl, nr) < 0.0:
                pr, ri = nr, i
            else:  # right crossed over left: left point is a corner
                apex = pl
                if not np.array_equal(points[-1], apex):
                    points.append(apex)
                    sides.append(+1)
                li = ri = i = li
                pl = pr = apex
                i += 1
                continue
        # tighten the left side
        if _area2(apex, pl, nl) <= 0.0:
            if np.array_equal(apex, pl) or _area2(apex, pr, nl) > 0.0:
                pl, li = nl, i
            else:  # left crossed over right: right point is a corner
                apex = pr
                if not np.array_equal(points[-1], apex):
                    points.append(apex)
                    sides.append(-1)
                li = ri = i = ri
                pl = pr = apex
                i += 1
                continue
        i += 1
    if not np.array_equal(points[-1], goal):
        points.append(goal)
        sides.append(0)
    pts = np.array(points)
    return Funnel(pts, np.array(sides[1:-1], dtype=int))
