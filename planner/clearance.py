"""Clearance stage: how close each planned path comes to a footprint, against the tracking margin.

A flown path lies off the planned one by the tracking's cross-track error; the scenario's
`tracking_margin` is the error the plan must absorb. The planner keeps what of it the building
offset does not cover as extra clearance from the offset keep-outs (planner.search's clearance,
the optimal stage's wall margin — there capped at a fifth of a triangle's height, so a street
narrower than that cannot hold it). This stage measures what the plan holds: the closest
approach of each aircraft's planned path (orbit and transit, its sampled trajectory) to the raw
footprints, and where it is, so that a plan that cannot keep the margin says so per aircraft.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from planner.planrecord import Plan


@dataclass(frozen=True)
class Clearance:
    """aircraft_id's planned path: footprint_m, its closest approach to a footprint [m], at
    point_m [m] (both None without footprints); margin_m, the scenario's tracking margin."""

    aircraft_id: str
    footprint_m: float | None
    point_m: tuple[float, float] | None
    margin_m: float

    @property
    def held(self) -> bool:
        """The planned path keeps the tracking margin from every footprint (1 mm slack)."""
        return self.footprint_m is None or self.footprint_m >= self.margin_m - 1e-3

    def warning(self) -> str:
        """One line for a margin not held ("" when held)."""
        if self.held:
            return ""
        x, y = self.point_m
        return (f"{self.aircraft_id}: the planned path passes {self.footprint_m:.2f} m from a "
                f"footprint at ({x:.0f}, {y:.0f}), inside the tracking margin "
                f"{self.margin_m:.2f} m")


def clearances(plan: Plan) -> tuple[Clearance, ...]:
    """Each aircraft's Clearance, in plan order (the nearest footprint found by an STRtree,
    no union of them: 3 ms for 3 aircraft among helsinki_block's 486)."""
    sc = plan.scenario
    tree = shapely.STRtree(sc.footprints) if sc.footprints else None
    out = []
    for ap in plan.aircraft:
        if tree is None:
            out.append(Clearance(ap.aircraft.id, None, None, sc.tracking_margin_m))
            continue
        tr = ap.trajectory
        path = shapely.linestrings(np.column_stack([tr.x_m, tr.y_m]))
        nearest, distance = tree.query_nearest(path, return_distance=True, all_matches=False)
        near, _ = shapely.shortest_line(path, sc.footprints[int(nearest[0])]).coords
        out.append(Clearance(ap.aircraft.id, float(distance[0]),
                             (float(near[0]), float(near[1])), sc.tracking_margin_m))
    return tuple(out)
