"""Funnel stage: the shortest path through a corridor (string pulling).

Mononen's "simple stupid funnel" form of the Lee–Preparata funnel algorithm: walk the portals
keeping a left and a right chain; when one side crosses the other, the crossed apex is a corner
of the shortest path. The walk never looks past the portal it has reached, so the walk over a
corridor's first k portals is the start of the walk over all of them: `FunnelWalk` walks a
corridor once and answers shortest paths to goals in any prefix from where that prefix ends.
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


def string_pull(corridor: Corridor, start_m, goal_m) -> Funnel:
    """Shortest path from start_m to goal_m [m] through all the corridor's portals."""
    return FunnelWalk(corridor, start_m).to(goal_m)


class FunnelWalk:
    """The funnel walk from start_m [m] over all portals of a corridor, kept so that shortest
    paths to goals in any prefix of the corridor cost only the walk's last steps."""

    def __init__(self, corridor: Corridor, start_m):
        right, left = corridor.portal_points
        start = (float(start_m[0]), float(start_m[1]))
        self._lefts, self._rights = [start, *left], [start, *right]
        self._points, self._sides = [start], [0]
        #: walk state the first time it reaches index i (i − 1 portals behind it)
        self._reached: list[tuple] = [()]
        _walk(self._lefts, self._rights, (1, *start, *start, 0, *start, 0), self._points,
              self._sides, self._reached)

    def to(self, goal_m, portals: int | None = None) -> Funnel:
        """Shortest path to goal_m [m] through the first `portals` portals (default all; the
        goal lies in corridor triangle `portals`)."""
        k = len(self._lefts) - 1 if portals is None else portals
        goal = (float(goal_m[0]), float(goal_m[1]))
        state = self._reached[k + 1]
        n = state[-1]
        points, sides = self._points[:n], self._sides[:n]
        _walk(self._lefts[:k + 1] + [goal], self._rights[:k + 1] + [goal], state[:-1],
              points, sides, None)
        if points[-1] != goal:
            points.append(goal)
            sides.append(0)
        return Funnel(np.array(points), np.array(sides[1:-1], dtype=int))


def _walk(lefts: list, rights: list, state: tuple, points: list, sides: list,
          reached: list | None) -> None:
    """Run the funnel walk over portals (lefts[i], rights[i]) from state (index i, apex a,
    left end l and its index, right end r and its index), appending corners to points and
    their sides (+1 left, −1 right); `reached` gets the state (and len(points)) at the first
    arrival at each index, the end included."""
    i, ax, ay, lx, ly, li, rx, ry, ri = state
    frontier = i - 1
    while i < len(lefts):
        if reached is not None and i > frontier:
            frontier = i
            reached.append((i, ax, ay, lx, ly, li, rx, ry, ri, len(points)))
        # cross products written out (hot loop)
        (nlx, nly), (nrx, nry) = lefts[i], rights[i]
        corner = 0
        if (rx - ax) * (nry - ay) - (nrx - ax) * (ry - ay) >= 0.0:  # the right may tighten
            if (ax == rx and ay == ry) or (lx - ax) * (nry - ay) - (nrx - ax) * (ly - ay) < 0.0:
                rx, ry, ri = nrx, nry, i
            else:  # right crossed over left: the left end is a corner
                corner, ax, ay, i = +1, lx, ly, li
        if not corner and (lx - ax) * (nly - ay) - (nlx - ax) * (ly - ay) <= 0.0:  # the left
            if (ax == lx and ay == ly) or (rx - ax) * (nly - ay) - (nlx - ax) * (ry - ay) > 0.0:
                lx, ly, li = nlx, nly, i
            else:  # left crossed over right: the right end is a corner
                corner, ax, ay, i = -1, rx, ry, ri
        if corner:
            if points[-1] != (ax, ay):
                points.append((ax, ay))
                sides.append(corner)
            lx, ly = rx, ry = ax, ay
            li = ri = i
        i += 1
    if reached is not None:
        reached.append((i, ax, ay, lx, ly, li, rx, ry, ri, len(points)))
