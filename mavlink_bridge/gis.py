"""GIS stage: a plan as GeoJSON (RFC 7946: lon/lat degrees, CRS84) for QGIS, geojson.io and
the like — per aircraft the planned path (LineString) with its arrival time and orbit, its
arrival point, the target, the domain, the footprints and the keep-outs — and the same as KML.

Coordinates are rounded to 1e-7° (about 1 cm, MAVLink's degE7) and keys sorted, so the same
plan gives the same bytes. Polygon exteriors run counter-clockwise (RFC 7946's right-hand
rule); every feature's `kind` says what it is.
"""

from __future__ import annotations

import json
import math
from xml.sax.saxutils import escape

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from salvo.geodesy import enu_to_geodetic
from salvo.planfile import Plan

_DEG_DECIMALS = 7


def _lonlat(plan: Plan, x_m, y_m) -> list[list[float]]:
    lat, lon, _ = enu_to_geodetic(plan.origin, np.asarray(x_m, float), np.asarray(y_m, float))
    return np.column_stack([np.round(np.atleast_1d(lon), _DEG_DECIMALS),
                            np.round(np.atleast_1d(lat), _DEG_DECIMALS)]).tolist()


def _polygon(plan: Plan, ring_m) -> dict:
    ring = np.asarray(orient(Polygon(ring_m), 1.0).exterior.coords)
    return {"type": "Polygon", "coordinates": [_lonlat(plan, ring[:, 0], ring[:, 1])]}


def _feature(geometry: dict, **properties) -> dict:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def plan_features(plan: Plan) -> list[dict]:
    """The GeoJSON features of a plan (module docstring), paths first."""
    feats = []
    for a in plan.aircraft:
        tr, ob = a.trajectory, a.orbit
        feats.append(_feature(
            {"type": "LineString", "coordinates": _lonlat(plan, tr.x_m, tr.y_m)},
            kind="path", aircraft=a.id, altitude_m=a.altitude_m,
            arrival_time_s=a.arrival_time_s, orbit_count=ob.count, orbit_time_s=ob.time_s,
            orbit_radius_m=ob.radius_m, orbit_direction=ob.direction,
            orbit_center=_lonlat(plan, *ob.center_m)[0]))
    for a in plan.aircraft:
        feats.append(_feature(
            {"type": "Point", "coordinates": _lonlat(plan, *a.arrival_point_m)[0]},
            kind="arrival", aircraft=a.id, arrival_time_s=a.arrival_time_s,
            arrival_course_deg=round(math.degrees(math.pi / 2 - a.arrival_heading_rad) % 360.0,
                                     6)))
    g = plan.geometry
    if g is not None:
        feats.append(_feature(_polygon(plan, g.target_m), kind="target"))
        feats.append(_feature(_polygon(plan, g.domain_m), kind="domain"))
        feats += [_feature(_polygon(plan, r), kind="keepout", index=k,
                           offset_m=plan.building_offset_m) for k, r in enumerate(g.keepouts_m)]
        feats += [_feature(_polygon(plan, r), kind="footprint", index=k)
                  for k, r in enumerate(g.footprints_m)]
    return feats


def geojson_text(plan: Plan) -> str:
    """A FeatureCollection of `plan_features`, deterministic text."""
    doc = {"type": "FeatureCollection", "name": plan.scenario_name or "salvo plan",
           "features": plan_features(plan)}
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False) + "\n"


_KML_STYLE = {"path": "ff0000ff", "arrival": "ff00ff00", "target": "7f00ff00",
              "domain": "3fffffff", "keepout": "7f0080ff", "footprint": "bf404040"}


def kml_text(plan: Plan) -> str:
    """The same features as KML 2.2 (Google Earth, QGIS): paths at their altitude above the
    origin (relativeToGround ≈ the origin's ground), polygons clamped to the ground."""
    alt0 = plan.origin.alt_m
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>',
           f"<name>{escape(plan.scenario_name or 'salvo plan')}</name>"]
    out += [f'<Style id="{k}"><LineStyle><color>{c}</color><width>2</width></LineStyle>'
            f"<PolyStyle><color>{c}</color></PolyStyle></Style>" for k, c in _KML_STYLE.items()]
    alts = {a.id: a.altitude_m for a in plan.aircraft}
    for f in plan_features(plan):
        p, geom = f["properties"], f["geometry"]
        name = p.get("aircraft", f"{p['kind']} {p.get('index', '')}".strip())
        desc = ", ".join(f"{k}={v}" for k, v in sorted(p.items()))
        if geom["type"] == "LineString":
            h = alts[p["aircraft"]]
            coords = " ".join(f"{x},{y},{h:.3f}" for x, y in geom["coordinates"])
            body = (f"<LineString><altitudeMode>relativeToGround</altitudeMode>"
                    f"<coordinates>{coords}</coordinates></LineString>")
        elif geom["type"] == "Point":
            x, y = geom["coordinates"]
            body = f"<Point><coordinates>{x},{y},0</coordinates></Point>"
        else:
            coords = " ".join(f"{x},{y},0" for x, y in geom["coordinates"][0])
            body = (f"<Polygon><outerBoundaryIs><LinearRing><coordinates>{coords}"
                    f"</coordinates></LinearRing></outerBoundaryIs></Polygon>")
        out.append(f"<Placemark><name>{escape(name)}</name>"
                   f"<description>{escape(desc)}</description>"
                   f"<styleUrl>#{p['kind']}</styleUrl>{body}</Placemark>")
    out.append(f"<!-- origin altitude {alt0} m AMSL --></Document></kml>")
    return "\n".join(out) + "\n"
