"""plan.json writer: the planner's records as the versioned, SI-unit document of
salvo/planfile.py (docs/plan_schema.md), rounded and serialised by its rules."""

from __future__ import annotations

import numpy as np
import shapely

from planner.clearance import Clearance, clearances
from planner.planrecord import AircraftPlan, Plan
from planner.trajectory import ARRAYS, Trajectory
from salvo.planfile import LENGTH_DECIMALS as _M
from salvo.planfile import SCHEMA, VERSION, dumps_plan_doc
from salvo.planfile import VALUE_DECIMALS as _X
from salvo.planfile import rounded as _r

#: solver statistics measured in wall time, left out of the (byte-deterministic) file
WALL_CLOCK_STATS = frozenset({"solve_time_s"})


def _list(x, nd=_X):
    return _r(x, nd).tolist()


def plan_to_dict(plan: Plan) -> dict:
    """The plan as a JSON-ready dict following schema salvo.plan v1."""
    sc = plan.scenario
    lim = sc.limits
    return {
        "schema": SCHEMA,
        "version": VERSION,
        "stage": plan.stage,
        "status": plan.status,
        "arrival_time_s": float(_r(plan.arrival_time_s)),
        "lead_id": plan.schedule.lead_id,
        "scenario": {
            "name": sc.name,
            "path": sc.path,
            "units_in_file": sc.units,
            "origin": {"lat_deg": sc.origin.lat_deg, "lon_deg": sc.origin.lon_deg,
                       "alt_m": sc.origin.alt_m},
            "limits": {k: float(_r(getattr(lim, k))) for k in
                       ("v_min_m_s", "v_max_m_s", "heading_rate_max_rad_s", "gamma_max_rad_s2",
                        "accel_max_m_s2")},
            "building_offset_m": float(_r(sc.building_offset_m, _M)),
            "tracking_margin_m": float(_r(sc.tracking_margin_m, _M)),
            "target_m": _ring(sc.target),
            # the geometry the fences and GIS exports need (the bridge never reads scenarios)
            "domain_m": _ring(sc.domain),
            "footprints_m": _rings(sc.footprints),
            "keepouts_m": _rings(sc.keepouts),
        },
        "aircraft": [_aircraft(ap, c) for ap, c in zip(plan.aircraft, clearances(plan),
                                                          strict=True)],
    }


def _ring(poly) -> list:
    """A polygon's exterior ring [m], without the closing vertex (keep-outs have no holes)."""
    return _rings([poly])[0]


def _rings(polys) -> list[list]:
    """`_ring` of each polygon, all rounded at once (a city map's 990 footprints and
    keep-outs in 8 ms, 28 ms one by one)."""
    if not len(polys):
        return []
    xy, which = shapely.get_coordinates(shapely.get_exterior_ring(np.array(polys, dtype=object)),
                                        return_index=True)
    rows = _r(xy, _M).tolist()
    ends = np.cumsum(np.bincount(which, minlength=len(polys))).tolist()
    return [rows[a:b - 1] for a, b in zip([0, *ends[:-1]], ends, strict=True)]


def _aircraft(ap: AircraftPlan, clearance: Clearance) -> dict:
    a, seed, slot, orbit = ap.aircraft, ap.seed, ap.slot, ap.slot.orbit
    poses, s = seed.sample()
    poses[-1, :2] = a.arrival_point_m
    orbit_poses, orbit_t = _orbit_samples(ap)
    t_transit = orbit.time_s + s / slot.transit_speed_m_s
    samples = np.vstack([orbit_poses, poses]) if len(orbit_poses) else poses
    samples_t = np.concatenate([orbit_t, t_transit]) if len(orbit_t) else t_transit
    return {
        "id": a.id,
        "altitude_m": float(_r(a.altitude_m, _M)),
        "start": {"x_m": float(_r(a.start_m[0], _M)), "y_m": float(_r(a.start_m[1], _M)),
                  "heading_rad": float(_r(a.start_heading_rad)),
                  "speed_m_s": float(_r(a.start_speed_m_s))},
        "target_edge": {"index": a.target_edge, "a_m": _list(a.edge_m[0], _M),
                        "b_m": _list(a.edge_m[1], _M)},
        "arrival_point_m": _list((ap.trajectory.x_m[-1], ap.trajectory.y_m[-1]), _M),
        "arrival_heading_rad": float(_r(a.final_heading_rad)),
        "arrival_time_s": float(_r(slot.arrival_time_s)),
        "orbit": {"count": orbit.count, "time_s": float(_r(orbit.time_s)),
                  "center_m": _list(orbit.center_m, _M), "radius_m": float(_r(orbit.radius_m, _M)),
                  "direction": orbit.direction, "speed_m_s": float(_r(orbit.speed_m_s))},
        "transit": {"time_s": float(_r(slot.transit_time_s)),
                    "speed_m_s": float(_r(slot.transit_speed_m_s)),
                    "length_m": float(_r(slot.transit_length_m, _M)), "status": slot.status},
        "seed": {
            "length_m": float(_r(seed.length_m, _M)),
            "time_s": float(_r(seed.time_s)),
            "turn_radius_m": float(_r(seed.turn_radius_m, _M)),
            "min_clearance_m": float(_r(seed.min_clearance_m, _M)),
            "segments": [{"kind": g.kind, "start_m": _list(g.start_m, _M),
                          "start_heading_rad": float(_r(g.start_heading_rad)),
                          "length_m": float(_r(g.length_m, _M)),
                          "curvature_1_m": float(_r(g.curvature_1_m))} for g in seed.segments],
            "samples": np.column_stack([_r(samples[:, :2], _M), _r(samples[:, 2])]).tolist(),
            "samples_t_s": _list(samples_t),
        },
        "corridor": {"triangles_m": _list(ap.corridor.coords_m, _M)},
        "trajectory": _trajectory(ap.trajectory),
        "clearance": {
            "footprint_m": None if clearance.footprint_m is None
            else float(_r(clearance.footprint_m, _M)),
            "point_m": None if clearance.point_m is None else _list(clearance.point_m, _M),
            "tracking_margin_held": clearance.held},
    }


def _orbit_samples(ap: AircraftPlan) -> tuple[np.ndarray, np.ndarray]:
    """Orbit poses (N, 3) ≤ 0.5 m apart (last one excluded: it is the transit's first) and
    their times [s]."""
    from planner.path import circle_segment, sample_segments

    a, orbit = ap.aircraft, ap.slot.orbit
    if not orbit.count:
        return np.zeros((0, 3)), np.zeros(0)
    seg = circle_segment((*a.start_m, a.start_heading_rad), orbit.radius_m, orbit.direction,
                         orbit.count)
    poses, s = sample_segments([seg], 0.5)
    return poses[:-1], s[:-1] / orbit.speed_m_s


def _trajectory(tr: Trajectory) -> dict:
    out = {"source": tr.source}
    for name in ARRAYS:
        arr = getattr(tr, name)
        nd = _M if name in ("x_m", "y_m") else _X
        out[name] = arr.astype(int).tolist() if name == "phase" else _list(arr, nd)
    if tr.stats:
        # wall-clock timings vary run to run; they go to stdout and bench/, not the plan file
        out["stats"] = {k: (float(_r(v)) if isinstance(v, float) else v)
                        for k, v in sorted(tr.stats.items()) if k not in WALL_CLOCK_STATS}
    return out


def dumps_plan(plan: Plan) -> str:
    """plan.json text: sorted keys, fixed rounding, so equal plans are equal bytes."""
    return dumps_plan_doc(plan_to_dict(plan))
