"""`salvo export --format plan|geojson|kml`: the .plan geofence, GeoJSON read back with
shapely in lon/lat (CRS84), KML parsed — all deterministic."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon, shape

from factories import PAPER
from harness.cli import main
from mavlink_bridge import files
from mavlink_bridge.fence import build_fence
from planner.plan import plan_heuristic
from planner.planjson import dumps_plan
from salvo.geodesy import enu_to_geodetic, geodetic_to_enu
from salvo.planfile import parse_plan
from salvo.scenario import load_scenario

RELEASE = "2025-05-01T12:00:00Z"


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    sc = load_scenario(PAPER)
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    path.write_text(dumps_plan(plan_heuristic(sc)))
    return sc, path, parse_plan(json.loads(path.read_text()), source=str(path))


def _export(path, fmt, out, *extra):
    assert main(["export", str(path), "--format", fmt, "-o", str(out), *extra]) == 0


def _local(sc, lonlat):
    ll = np.asarray(lonlat, dtype=float)
    e, n, _ = geodetic_to_enu(sc.origin, ll[:, 1], ll[:, 0])
    return np.column_stack([e, n])


def test_qgc_plan_carries_the_fence_as_geofence_polygons(paper, tmp_path):
    sc, path, plan = paper
    _export(path, "plan", tmp_path, "--release", RELEASE)
    _export(path, "plan", tmp_path / "again", "--release", RELEASE)
    assert (tmp_path / "A1.plan").read_bytes() == (tmp_path / "again" / "A1.plan").read_bytes()
    polys = files.read_plan_geofence(tmp_path / "A1.plan")
    fence = build_fence(plan)
    assert [inc for inc, _ in polys] == [True] + [False] * (len(fence.polygons) - 1)
    for (_, latlon), fp in zip(polys, fence.polygons, strict=True):
        back = _local(sc, [(lon, lat) for lat, lon in latlon])
        assert np.abs(back - fp.ring_m).max() < 0.02  # degE7 rounding, about 1 cm
    exclusions = shapely.union_all([Polygon(_local(sc, [(b, a) for a, b in ll]))
                                    for inc, ll in polys if not inc])
    assert all(exclusions.covers(f) for f in sc.footprints)
    # the mission is unchanged by the fence, and --no-fence leaves the geofence empty
    _export(path, "plan", tmp_path / "bare", "--release", RELEASE, "--no-fence")
    assert files.read_plan_file(tmp_path / "A1.plan") == \
        files.read_plan_file(tmp_path / "bare" / "A1.plan")
    assert files.read_plan_geofence(tmp_path / "bare" / "A1.plan") == []


def test_geojson_reads_back_in_lon_lat_with_every_planned_element(paper, tmp_path):
    sc, path, plan = paper
    _export(path, "geojson", tmp_path / "a")
    _export(path, "geojson", tmp_path / "b")
    raw = (tmp_path / "a" / "plan.geojson").read_bytes()
    assert raw == (tmp_path / "b" / "plan.geojson").read_bytes()
    doc = json.loads(raw)
    assert doc["type"] == "FeatureCollection"
    by_kind: dict[str, list] = {}
    for f in doc["features"]:
        geom = shape(f["geometry"])
        assert geom.is_valid
        by_kind.setdefault(f["properties"]["kind"], []).append((geom, f["properties"]))
    assert len(by_kind["path"]) == len(by_kind["arrival"]) == len(plan.aircraft)
    assert len(by_kind["keepout"]) == len(by_kind["footprint"]) == len(sc.footprints)
    lat0, lon0 = sc.origin.lat_deg, sc.origin.lon_deg
    for a, (line, props) in zip(plan.aircraft, by_kind["path"], strict=True):
        assert isinstance(line, LineString) and props["aircraft"] == a.id
        assert props["arrival_time_s"] == a.arrival_time_s
        assert props["orbit_count"] == a.orbit.count
        xy = np.asarray(line.coords)
        assert abs(xy[:, 0] - lon0).max() < 0.05 and abs(xy[:, 1] - lat0).max() < 0.05  # lon, lat
        back = _local(sc, xy)
        assert np.abs(back - np.column_stack([a.trajectory.x_m, a.trajectory.y_m])).max() < 0.02
    for a, (pt, props) in zip(plan.aircraft, by_kind["arrival"], strict=True):
        assert np.abs(_local(sc, [pt.coords[0]])[0] - a.arrival_point_m).max() < 0.02
        assert props["aircraft"] == a.id and props["arrival_time_s"] == a.arrival_time_s
    target = by_kind["target"][0][0]
    lat, lon, _ = enu_to_geodetic(sc.origin, *sc.target.centroid.coords[0])
    assert target.exterior.is_ccw and target.contains(shapely.Point(lon, lat))
    for (keep, _), (foot, _) in zip(by_kind["keepout"], by_kind["footprint"], strict=True):
        assert keep.covers(foot) and keep.area > foot.area


def test_kml_has_one_placemark_per_feature(paper, tmp_path):
    sc, path, plan = paper
    _export(path, "kml", tmp_path)
    root = ET.parse(tmp_path / "plan.kml").getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    marks = root.findall(".//k:Placemark", ns)
    assert len(marks) == 2 * len(plan.aircraft) + 2 + 2 * len(sc.footprints)
    lines = root.findall(".//k:LineString/k:coordinates", ns)
    first = [tuple(map(float, c.split(","))) for c in lines[0].text.split()]
    assert first[0][2] == pytest.approx(plan.aircraft[0].altitude_m, abs=1e-3)
    assert len(first) == len(plan.aircraft[0].trajectory.t_s)
