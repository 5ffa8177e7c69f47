"""Fence stage: the plan's keep-outs as an ArduPilot geofence — exclusion polygons around the
buildings, the planning domain as the inclusion polygon — for MAVLink (MAV_MISSION_TYPE_FENCE)
and for QGroundControl's `.plan` `geoFence`.

Simplification (why a fence is not simply the keep-outs): ArduPlane stores a fence in a small
storage area and a polygon's vertex count in one byte. So the exclusion polygons are

1. the footprints grown by *half* the safety offset (mitred, as the scenario grows keep-outs)
   and merged where they touch — one polygon per block of buildings, holes filled;
2. each simplified (Douglas–Peucker) with a tolerance of 0.45 × the offset, halved until the
   result still contains every footprint of the block and stays inside the keep-outs (holes
   enclosed by keep-outs count as inside: nothing can fly there).

A fence polygon therefore lies between the footprints and the keep-outs the planner avoided: a
vehicle flying the plan never breaches it, one that strays into a keep-out deeper than about
half the offset does. Storage is counted as ArduPilot's AC_PolyFence_loader does — a 4-byte
header, per polygon 1 type byte, 1 count byte and 8 bytes per vertex — against
`FENCE_STORAGE_BYTES`; a fence that does not fit is a `FenceError` naming what it needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from mavlink_bridge.wire import MissionItem, mavlink
from salvo.errors import SalvoError
from salvo.geodesy import enu_to_geodetic
from salvo.planfile import Plan, PlanFileError

#: ArduPlane's fence storage on a board with 16 KB of storage (Pixhawk class): the three
#: StorageFence areas of its StorageManager layout, 160 + 256 + 256 bytes. Boards with an SD
#: card can hold more (BRD_SD_FENCE, kB): pass that as `storage_bytes`.
FENCE_STORAGE_BYTES = 672
#: a polygon's vertex count is stored in one byte
MAX_POLYGON_VERTICES = 255
#: keep-outs and footprints use the scenario's mitre limit (salvo.scenario.MITRE_LIMIT)
_MITRE_LIMIT = 3.0
#: first simplification tolerance as a fraction of the safety offset
_FIRST_TOLERANCE = 0.45
_FENCE = mavlink.MAV_MISSION_TYPE_FENCE


class FenceError(SalvoError):
    """The keep-outs cannot be an autopilot fence (too large, or not in the plan)."""


@dataclass(frozen=True, eq=False)
class FencePolygon:
    """One fence polygon: local x/y [m] (N, 2), counter-clockwise, no closing vertex."""

    inclusion: bool
    ring_m: np.ndarray

    @property
    def n(self) -> int:
        return len(self.ring_m)


@dataclass(frozen=True, eq=False)
class Fence:
    """The fence of a plan: the inclusion polygon (domain) first, then the exclusions."""

    polygons: tuple[FencePolygon, ...]
    storage_capacity_bytes: int

    @property
    def storage_bytes(self) -> int:
        return storage_bytes([p.n for p in self.polygons])

    @property
    def n_vertices(self) -> int:
        return sum(p.n for p in self.polygons)


def storage_bytes(vertex_counts) -> int:
    """Bytes ArduPilot's fence storage needs for polygons of these vertex counts."""
    return 4 + sum(2 + 8 * n for n in vertex_counts)


def _ring(poly: Polygon) -> np.ndarray:
    return np.asarray(orient(poly, 1.0).exterior.coords)[:-1]


def exclusion_rings(footprints_m, keepouts_m, offset_m: float) -> list[np.ndarray]:
    """The simplified exclusion polygons (module docstring) as (N, 2) rings [m]."""
    feet = [shapely.make_valid(Polygon(r)) for r in footprints_m]
    if not feet:
        return []
    outer = shapely.union_all([Polygon(r) for r in keepouts_m])
    outer_filled = shapely.union_all([Polygon(p.exterior) for p in getattr(outer, "geoms",
                                                                         [outer])])
    allowed = outer_filled.buffer(1e-6)
    half = offset_m / 2.0
    grown = [f.buffer(half, join_style="mitre", mitre_limit=_MITRE_LIMIT) if half > 0 else f
             for f in feet]
    merged = shapely.union_all(grown)
    foot_union = shapely.union_all(feet)
    rings = []
    for part in getattr(merged, "geoms", [merged]):
        if not isinstance(part, Polygon) or part.is_empty:
            continue
        shell = Polygon(part.exterior)
        inside = foot_union.intersection(shell)
        best = shell
        tol = _FIRST_TOLERANCE * offset_m
        while tol > 1e-3:
            s = shell.simplify(tol, preserve_topology=True)
            if isinstance(s, Polygon) and s.is_valid and s.covers(inside) \
                    and allowed.covers(s):
                best = s
                break
            tol /= 2.0
        rings.append(_ring(best))
    return rings


def build_fence(plan: Plan, *, storage_capacity_bytes: int = FENCE_STORAGE_BYTES) -> Fence:
    """The fence of `plan` (needs the scenario polygons plan.json carries); FenceError if it
    needs more storage or vertices than the autopilot holds."""
    g = plan.geometry
    if g is None:
        raise PlanFileError(plan.source, "scenario.domain_m", "missing: this plan.json has no "
                            "keep-out polygons (written before fences existed); run salvo plan "
                            "again")
    polys = [FencePolygon(True, _ring(Polygon(g.domain_m)))]
    polys += [FencePolygon(False, r) for r in
              exclusion_rings(g.footprints_m, g.keepouts_m, plan.building_offset_m)]
    fence = Fence(tuple(polys), storage_capacity_bytes)
    big = [k for k, p in enumerate(polys) if p.n > MAX_POLYGON_VERTICES]
    if big:
        raise FenceError(f"{plan.source}: fence: polygon {big[0]} has {polys[big[0]].n} "
                         f"vertices after simplification, the autopilot stores at most "
                         f"{MAX_POLYGON_VERTICES} per polygon")
    if fence.storage_bytes > storage_capacity_bytes:
        raise FenceError(f"{plan.source}: fence: {len(polys)} polygons with {fence.n_vertices} "
                         f"vertices need {fence.storage_bytes} bytes, the autopilot holds "
                         f"{storage_capacity_bytes} (ArduPlane on a 16 KB board: "
                         f"{FENCE_STORAGE_BYTES}; more with BRD_SD_FENCE, see --fence-storage)")
    return fence


def geodetic_rings(fence: Fence, plan: Plan) -> list[tuple[bool, np.ndarray]]:
    """(inclusion, (N, 2) [lat_degE7, lon_degE7] ints) per polygon."""
    out = []
    for p in fence.polygons:
        lat, lon, _ = enu_to_geodetic(plan.origin, p.ring_m[:, 0], p.ring_m[:, 1])
        out.append((p.inclusion, np.column_stack([np.round(np.asarray(lat) * 1e7),
                                                  np.round(np.asarray(lon) * 1e7)]
                                                 ).astype(np.int64)))
    return out


def fence_items(fence: Fence, plan: Plan) -> tuple[MissionItem, ...]:
    """MISSION_ITEM_INTs of mission_type FENCE, one per vertex: POLYGON_VERTEX_INCLUSION /
    _EXCLUSION, param1 = the polygon's vertex count, x/y lat/lon degE7. Frame, z and
    autocontinue are what ArduPilot reads back (MAV_FRAME_GLOBAL, 0, 0), so a verified
    upload compares equal."""
    items = []
    for inclusion, ring in geodetic_rings(fence, plan):
        cmd = (mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if inclusion
               else mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
        for lat, lon in ring:
            items.append(MissionItem(seq=len(items), frame=mavlink.MAV_FRAME_GLOBAL, command=cmd,
                                     autocontinue=0, param1=float(len(ring)), x=int(lat),
                                     y=int(lon), mission_type=_FENCE))
    return tuple(items)


def qgc_geofence(fence: Fence | None, plan: Plan) -> dict:
    """QGroundControl's `geoFence` object (version 2) for a .plan file."""
    polygons = [] if fence is None else [
        {"inclusion": inclusion, "polygon": [[int(a) / 1e7, int(b) / 1e7] for a, b in ring],
         "version": 1}
        for inclusion, ring in geodetic_rings(fence, plan)]
    return {"circles": [], "polygons": polygons, "version": 2}
