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


def string_pull(corridor: Corridor, start_m, goal_m) -> Funnel:
    """Shortest path from start_m to goal_m [m] through the corridor's portals."""
    right, left = corridor.portals_m[:, 0], corridor.portals_m[:, 1]
    start = (float(start_m[0]), float(start_m[1]))
    goal = (float(goal_m[0]), float(goal_m[1]))
    lefts = [start, *map(tuple, left.tolist()), goal]
    rights = [start, *map(tuple, right.tolist()), goal]
    points, sides = [start], [0]
    apex = pl = pr = start
    li = ri = 0
    i = 1
    while i < len(lefts):
        nl, nr = lefts[i], rights[i]
        if _area2(apex, pr, nr) >= 0.0:  # the right side may tighten
            if apex == pr or _area2(apex, pl, nr) < 0.0:
                pr, ri = nr, i
            else:  # right crossed over left: the left point is a corner
                apex, i = pl, li
                if points[-1] != apex:
                    points.append(apex)
                    sides.append(+1)
                pl = pr = apex
                li = ri = i
                i += 1
                continue
        if _area2(apex, pl, nl) <= 0.0:  # the left side may tighten
            if apex == pl or _area2(apex, pr, nl) > 0.0:
                pl, li = nl, i
            else:  # left crossed over right: the right point is a corner
                apex, i = pr, ri
                if points[-1] != apex:
                    points.append(apex)
                    sides.append(-1)
                pl = pr = apex
                li = ri = i
                i += 1
                continue
        i += 1
    if points[-1] != goal:
        points.append(goal)
        sides.append(0)
    return Funnel(np.array(points), np.array(sides[1:-1], dtype=int))
