"""Scenario stage: read a `scenarios/*.toml` file into a validated, SI-unit `Scenario` record.

Inside salvo every length is metres, every time seconds, every angle radians, headings in the
mathematical convention (0 = +x/east, counter-clockwise). The file says its own length unit
(`units = "ft" | "m"`); angles in the file are degrees. Local x/y are east/north metres of the
geodetic `origin`, and scenario (0, 0) stays (0, 0).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry

from salvo.airframe import (
    HELD_SPEED_FACTOR,
    ArduPlaneParams,
    arduplane_params,
    check_arduplane_table,
)
from salvo.errors import ScenarioError

FT = 0.3048
UNIT_TO_M = {"ft": FT, "m": 1.0}
#: Mitre limit for the building offset: sharp footprint corners are bevelled past 3 offsets.
MITRE_LIMIT = 3.0
#: default `tracking_margin` [m]: the cross-track error a plan must absorb without the flown
#: path entering a footprint (see README, "Tracking margin", for where the figure comes from)
TRACKING_MARGIN_M = 3.0

_TOP_KEYS = {
    "name", "description", "units", "building_offset", "min_portal_width", "tracking_margin",
    "origin", "domain", "target", "keepouts", "limits", "aircraft", "arduplane",
}
_REQUIRED_TOP = ("units", "origin", "domain", "target", "limits", "aircraft")
_ORIGIN_KEYS = {"lat_deg", "lon_deg", "alt_m"}
_LIMIT_KEYS = {"v_min", "v_max", "heading_rate_max_deg_s", "gamma_max_deg_s2", "accel_max"}
_AIRCRAFT_KEYS = {"id", "start", "heading_deg", "speed", "altitude", "target_edge",
                  "final_heading_deg"}
_KEEPOUT_KEYS = {"polygons", "geojson"}


@dataclass(frozen=True)
class Origin:
    """Geodetic anchor of the local east/north frame (WGS-84 degrees, altitude AMSL metres)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class Limits:
    """Vehicle limits of the paper's unicycle model, SI units."""

    v_min_m_s: float
    v_max_m_s: float
    heading_rate_max_rad_s: float
    gamma_max_rad_s2: float
    accel_max_m_s2: float

    @property
    def min_turn_radius_m(self) -> float:
        """Tightest turn radius at full speed, R = v_max / θ̇_max [m]."""
        return self.v_max_m_s / self.heading_rate_max_rad_s


@dataclass(frozen=True)
class Aircraft:
    """One aircraft: its start state, altitude and the target edge it must arrive on."""

    id: str
    start_m: tuple[float, float]
    start_heading_rad: float
    start_speed_m_s: float
    altitude_m: float
    target_edge: int
    edge_m: tuple[tuple[float, float], tuple[float, float]]
    arrival_point_m: tuple[float, float]
    final_heading_rad: float
    #: target_edge = "auto" in the file: the planner assigns the edge (`target_edge` is then a
    #: provisional free edge), arriving along its inward normal
    edge_auto: bool = False


@dataclass(frozen=True)
class Scenario:
    """A validated planning problem in SI units (x/y east/north metres of `origin`).

    `keepouts` are the footprints grown by `building_offset_m` (mitred joins); `footprints`
    the raw ones, used to judge building entries.
    """

    name: str
    path: str
    units: str
    origin: Origin
    domain: Polygon
    target: Polygon
    footprints: tuple[Polygon, ...]
    keepouts: tuple[Polygon, ...]
    keepout_union: BaseGeometry
    building_offset_m: float
    min_portal_width_m: float
    limits: Limits
    aircraft: tuple[Aircraft, ...]
    warnings: tuple[str, ...] = ()
    #: the `[arduplane]` table: ArduPlane parameters the aircraft fly with (`salvo.airframe`)
    arduplane: dict = field(default_factory=dict)
    #: cross-track error [m] the plan must absorb without the flown path entering a footprint
    tracking_margin_m: float = TRACKING_MARGIN_M

    @property
    def extra_clearance_m(self) -> float:
        """Clearance [m] the plan keeps beyond the offset keep-outs: what of the tracking
        margin the building offset does not already cover (0 when it covers it all)."""
        return max(0.0, self.tracking_margin_m - self.building_offset_m)

    def arduplane_params(self, aircraft: Aircraft) -> ArduPlaneParams:
        """The ArduPlane parameters `aircraft` flies with: the table, the rest derived from
        the limits (`salvo.airframe`)."""
        lim = self.limits
        return arduplane_params(self.arduplane, v_min_m_s=lim.v_min_m_s,
                                v_max_m_s=lim.v_max_m_s, turn_radius_m=lim.min_turn_radius_m,
                                cruise_m_s=aircraft.start_speed_m_s)

    def held_by_arduplane(self) -> Scenario:
        """This scenario with the speeds its ArduPlanes hold on a ground-kept schedule: v_min
        raised to HELD_SPEED_FACTOR × the slowest AIRSPEED_MIN (start speeds with it), for a
        plan `salvo check` flies on the ArduPlane model; unchanged when already above.
        ScenarioError when that leaves no speed band below v_max."""
        lo = HELD_SPEED_FACTOR * max(self.arduplane_params(a).AIRSPEED_MIN
                                     for a in self.aircraft)
        lim = self.limits
        if lo <= lim.v_min_m_s:
            return self
        if lo >= lim.v_max_m_s:
            raise ScenarioError(self.path, "limits.v_max",
                                f"ArduPlane holds no speed below v_max {lim.v_max_m_s:.2f} "
                                f"m/s: its slowest held speed is {lo:.2f} m/s "
                                f"({HELD_SPEED_FACTOR:g} x AIRSPEED_MIN)")
        aircraft = tuple(dataclasses.replace(a, start_speed_m_s=max(a.start_speed_m_s, lo))
                         for a in self.aircraft)
        # the same ArduPlanes: their parameters as derived from the limits before the change
        flown = {k: v for k, v in self.arduplane_params(self.aircraft[0]).as_dict().items()
                 if k != "AIRSPEED_CRUISE"}
        return dataclasses.replace(self, limits=dataclasses.replace(lim, v_min_m_s=lo),
                                   aircraft=aircraft, arduplane={**flown, **self.arduplane})

    @property
    def free_space(self) -> BaseGeometry:
        """Domain minus offset keep-outs minus the target polygon [m]."""
        return self.domain.difference(self.keepout_union).difference(self.target)


class _Reader:
    """Field access with errors that name the file, the field and the value."""

    def __init__(self, path: str):
        self.path = path

    def fail(self, field: str, message: str) -> ScenarioError:
        return ScenarioError(self.path, field, message)

    def table(self, data: Any, field: str, allowed: set[str], required: tuple[str, ...] = ()):
        if not isinstance(data, dict):
            raise self.fail(field, f"expected a table, got {_show(data)}")
        for key in sorted(data):
            if key not in allowed:
                where = f"{field}.{key}" if field else key
                raise self.fail(where, f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for key in required:
            if key not in data:
                where = f"{field}.{key}" if field else key
                raise self.fail(where, "missing required field")
        return data

    def number(self, value: Any, field: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, f"expected a number, got {_show(value)}")
        if not math.isfinite(value):
            raise self.fail(field, f"must be finite, got {value}")
        if abs(value) > 1e9:
            raise self.fail(field, f"implausibly large value {value:g}")
        return float(value)

    def positive(self, value: Any, field: str) -> float:
        v = self.number(value, field)
        if v <= 0:
            raise self.fail(field, f"must be positive, got {_fmt(v)}")
        return v

    def point(self, value: Any, field: str, scale: float) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(field, f"expected [x, y], got {_show(value)}")
        return (self.number(value[0], f"{field}[0]") * scale,
                self.number(value[1], f"{field}[1]") * scale)

    def polygon(self, value: Any, field: str, scale: float) -> Polygon:
        if not isinstance(value, list) or len(value) < 3:
            raise self.fail(field, f"expected a list of at least 3 [x, y] points, got "
                                   f"{_show(value)}")
        pts = [self.point(p, f"{field}[{i}]", scale) for i, p in enumerate(value)]
        if pts[0] == pts[-1]:
            pts = pts[:-1]
        poly = Polygon(pts)
        if len(pts) < 3 or poly.convex_hull.area <= 1e-9:
            raise self.fail(field, "degenerate polygon (zero area)")
        if not poly.is_valid:
            reason = shapely.is_valid_reason(poly)
            where = reason[reason.find("[") + 1:reason.find("]")].split() if "[" in reason else []
            if len(where) == 2:
                x, y = (float(v) / scale for v in where)
                reason = f"{reason[:reason.find('[')].lower()} at ({x:g}, {y:g})"
            raise self.fail(field, f"invalid polygon: {reason}")
        return poly


def _show(value: Any) -> str:
    text = json.dumps(value, default=str) if not isinstance(value, str) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _fmt(v: float) -> str:
    return f"{v:g}"


def bundled_scenarios() -> dict[str, Path]:
    """The example scenarios installed with salvo (the `scenarios` package): name → file."""
    folder = Path(importlib.resources.files("scenarios"))
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}


def resolve_scenario(path: str | Path) -> Path:
    """`path` itself when it exists or names a folder; else the bundled example of that name
    (`paper_strike` or `paper_strike.toml`), so `salvo check paper_strike` works after a plain
    `pip install`; else `path` (for the caller's 'cannot read' error)."""
    path = Path(path)
    if path.exists() or len(path.parts) != 1:
        return path
    name = path.stem if path.suffix == ".toml" else path.name
    return bundled_scenarios().get(name, path)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (or a bundled example by name, `resolve_scenario`);
    raise `ScenarioError` naming file, field and value."""
    shown = str(path)
    path = resolve_scenario(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        hint = f" (bundled examples: {', '.join(bundled_scenarios())})" if len(
            path.parts) == 1 else ""
        raise ScenarioError(shown, "file",
                            f"cannot read: {exc.strerror or exc}{hint}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(shown, "file", f"not UTF-8 text (byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(shown, "file", f"not valid TOML: {exc}") from None
    return parse_scenario(data, path=shown, base_dir=path.parent,
                          default_name=path.stem)


def parse_scenario(data: dict, *, path: str = "<scenario>", base_dir: Path | None = None,
                   default_name: str = "scenario") -> Scenario:
    """Validate a parsed scenario table (the TOML document) into a `Scenario`."""
    r = _Reader(path)
    if not data:
        raise r.fail("file", "empty scenario")
    r.table(data, "", _TOP_KEYS, _REQUIRED_TOP)
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise r.fail("name", f"expected a non-empty string, got {_show(name)}")
    units = data["units"]
    if not isinstance(units, str) or units not in UNIT_TO_M:
        raise r.fail("units", f"expected \"ft\" or \"m\", got {_show(units)}")
    s = UNIT_TO_M[units]

    org = r.table(data["origin"], "origin", _ORIGIN_KEYS, tuple(sorted(_ORIGIN_KEYS)))
    origin = Origin(r.number(org["lat_deg"], "origin.lat_deg"),
                    r.number(org["lon_deg"], "origin.lon_deg"),
                    r.number(org["alt_m"], "origin.alt_m"))
    if not -90 <= origin.lat_deg <= 90:
        raise r.fail("origin.lat_deg", f"latitude {_fmt(origin.lat_deg)} outside [-90, 90]")
    if not -180 <= origin.lon_deg <= 180:
        raise r.fail("origin.lon_deg", f"longitude {_fmt(origin.lon_deg)} outside [-180, 180]")

    dom = r.table(data["domain"], "domain", {"polygon"}, ("polygon",))
    domain = r.polygon(dom["polygon"], "domain.polygon", s)
    tgt = r.table(data["target"], "target", {"polygon"}, ("polygon",))
    target = r.polygon(tgt["polygon"], "target.polygon", s)
    if not domain.contains(target):
        raise r.fail("target.polygon", "target is not inside the domain")

    offset = r.number(data.get("building_offset", 0.0), "building_offset") * s
    if offset < 0:
        raise r.fail("building_offset", f"must be >= 0, got {_fmt(offset / s)}")
    min_width = r.number(data.get("min_portal_width", 0.0), "min_portal_width") * s
    if min_width < 0:
        raise r.fail("min_portal_width", f"must be >= 0, got {_fmt(min_width / s)}")
    tracking = (r.number(data["tracking_margin"], "tracking_margin") * s
                if "tracking_margin" in data else TRACKING_MARGIN_M)
    if tracking < 0:
        raise r.fail("tracking_margin", f"must be >= 0, got {_fmt(tracking / s)}")

    footprints = _read_keepouts(r, data.get("keepouts", {}), s, origin, base_dir)
    keepouts = _grown(footprints, offset)
    union = shapely.union_all(keepouts) if keepouts else Polygon()

    limits = _read_limits(r, data["limits"], s)
    aircraft, warns = _read_aircraft(r, data["aircraft"], s, domain, target, union, limits,
                                     footprints)
    return Scenario(
        name=name, path=path, units=units, origin=origin, domain=domain, target=target,
        footprints=footprints, keepouts=keepouts, keepout_union=union,
        building_offset_m=offset, min_portal_width_m=min_width, limits=limits,
        aircraft=aircraft, warnings=tuple(warns), tracking_margin_m=tracking,
        arduplane=check_arduplane_table(r.table(data.get("arduplane", {}), "arduplane",
                                                set(data.get("arduplane", {}))), r.fail),
    )


def _grown(footprints: tuple[Polygon, ...], offset_m: float) -> tuple[Polygon, ...]:
    """Keep-outs = footprints grown by the safety offset with mitred joins [m] (one
    vectorised buffer: a city map's 487 footprints in 18 ms, 46 ms one by one)."""
    if offset_m == 0 or not footprints:
        return footprints
    return tuple(shapely.buffer(np.array(footprints, dtype=object), offset_m,
                                join_style="mitre", mitre_limit=MITRE_LIMIT))


def _read_keepouts(r: _Reader, spec: Any, s: float, origin: Origin,
                   base_dir: Path | None) -> tuple[Polygon, ...]:
    spec = r.table(spec, "keepouts", _KEEPOUT_KEYS)
    polys: list[Polygon] = []
    inline = spec.get("polygons", [])
    if not isinstance(inline, list):
        raise r.fail("keepouts.polygons", f"expected a list of polygons, got {_show(inline)}")
    for i, p in enumerate(inline):
        polys.append(r.polygon(p, f"keepouts.polygons[{i}]", s))
    if "geojson" in spec:
        rel = spec["geojson"]
        if not isinstance(rel, str):
            raise r.fail("keepouts.geojson", f"expected a file path, got {_show(rel)}")
        polys.extend(_read_geojson(r, rel, origin, base_dir))
    return tuple(polys)


def _read_geojson(r: _Reader, rel: str, origin: Origin,
                  base_dir: Path | None) -> list[Polygon]:
    """Footprints from a CRS84 (lon/lat) GeoJSON file, projected to local ENU metres."""
    gpath = Path(rel) if base_dir is None else (base_dir / rel)
    try:
        doc = json.loads(gpath.read_text(encoding="utf-8"))
    except OSError as exc:
        raise r.fail("keepouts.geojson", f"cannot read {rel!r}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise r.fail("keepouts.geojson", f"{rel!r} is not JSON: {exc}") from None
    feats = doc.get("features") if isinstance(doc, dict) else None
    if not isinstance(feats, list):
        raise r.fail("keepouts.geojson", f"{rel!r} is not a GeoJSON FeatureCollection")
    rings: list[np.ndarray] = []
    for k, feat in enumerate(feats):
        geom = (feat or {}).get("geometry") or {}
        kind, coords = geom.get("type"), geom.get("coordinates")
        if kind == "Polygon":
            parts = [coords]
        elif kind == "MultiPolygon":
            parts = coords
        else:
            continue
        try:
            rings.extend(np.asarray(part[0], dtype=float)[:, :2] for part in parts)
        except (TypeError, ValueError, IndexError):
            raise r.fail("keepouts.geojson", f"{rel!r}: feature {k} has malformed "
                                             "coordinates") from None
    import pymap3d  # here, not at the top: only GeoJSON needs it (0.1 s of every start-up)

    rings = [ring for ring in rings if len(ring) >= 4 and np.all(np.isfinite(ring))]
    if not rings:
        return []
    # all rings projected at once, and made polygons at once (a city map's 487: 3 ms and
    # 11 ms, were 47 ms and 28 ms one by one; the same coordinates)
    lon_lat = np.concatenate(rings)
    e, n, _ = pymap3d.geodetic2enu(lon_lat[:, 1], lon_lat[:, 0], origin.alt_m, origin.lat_deg,
                                   origin.lon_deg, origin.alt_m)
    which = np.repeat(np.arange(len(rings)), [len(ring) for ring in rings])
    valid = shapely.make_valid(shapely.polygons(shapely.linearrings(np.column_stack([e, n]),
                                                                    indices=which)))
    return [g for poly in valid for g in getattr(poly, "geoms", [poly])
            if isinstance(g, Polygon) and g.area > 0.01]


def _read_limits(r: _Reader, spec: Any, s: float) -> Limits:
    spec = r.table(spec, "limits", _LIMIT_KEYS, tuple(sorted(_LIMIT_KEYS)))
    limits = Limits(
        v_min_m_s=r.positive(spec["v_min"], "limits.v_min") * s,
        v_max_m_s=r.positive(spec["v_max"], "limits.v_max") * s,
        heading_rate_max_rad_s=math.radians(
            r.positive(spec["heading_rate_max_deg_s"], "limits.heading_rate_max_deg_s")),
        gamma_max_rad_s2=math.radians(
            r.positive(spec["gamma_max_deg_s2"], "limits.gamma_max_deg_s2")),
        accel_max_m_s2=r.positive(spec["accel_max"], "limits.accel_max") * s,
    )
    if limits.v_min_m_s >= limits.v_max_m_s:
        raise r.fail("limits.v_min", f"v_min {_fmt(spec['v_min'])} must be below v_max "
                                     f"{_fmt(spec['v_max'])}")
    return limits


def _edge(target: Polygon, k: int) -> tuple[tuple[float, float], tuple[float, float]]:
    pts = list(target.exterior.coords)[:-1]
    a, b = pts[k], pts[(k + 1) % len(pts)]
    return (float(a[0]), float(a[1])), (float(b[0]), float(b[1]))


def inward_heading(target: Polygon, k: int) -> float:
    """Heading [rad] of the normal of target edge k pointing into the target."""
    (ax, ay), (bx, by) = _edge(target, k)
    nx, ny = -(by - ay), bx - ax
    mx, my = (ax + bx) / 2, (ay + by) / 2
    probe = 1e-6 * max(target.length, 1.0)
    norm = math.hypot(nx, ny)
    if not target.contains(Point(mx + probe * nx / norm, my + probe * ny / norm)):
        nx, ny = -nx, -ny
    return math.atan2(ny, nx)


def _read_aircraft(r: _Reader, spec: Any, s: float, domain: Polygon, target: Polygon,
                   keepouts: BaseGeometry, limits: Limits, footprints=()):
    if not isinstance(spec, list) or not spec:
        raise r.fail("aircraft", "expected at least one [[aircraft]] entry")
    n_edges = len(target.exterior.coords) - 1
    if len(spec) > n_edges:
        raise r.fail("aircraft", f"{len(spec)} aircraft but the target has only {n_edges} "
                                 "edges (one edge per aircraft)")
    out, warns, seen_ids, seen_edges = [], [], {}, {}
    for i, a in enumerate(spec):
        f = f"aircraft[{i}]"
        r.table(a, f, _AIRCRAFT_KEYS, tuple(sorted(_AIRCRAFT_KEYS)))
        ident = a["id"]
        if not isinstance(ident, str) or not ident or not ident.isprintable():
            raise r.fail(f"{f}.id", f"expected a non-empty string, got {_show(ident)}")
        if ident in seen_ids:
            raise r.fail(f"{f}.id", f"duplicate id {ident!r} (also aircraft[{seen_ids[ident]}])")
        seen_ids[ident] = i
        start = r.point(a["start"], f"{f}.start", s)
        heading = math.radians(r.number(a["heading_deg"], f"{f}.heading_deg"))
        speed = r.positive(a["speed"], f"{f}.speed") * s
        if not limits.v_min_m_s - 1e-9 <= speed <= limits.v_max_m_s + 1e-9:
            raise r.fail(f"{f}.speed", f"{_fmt(speed / s)} outside limits [v_min, v_max] = "
                                       f"[{_fmt(limits.v_min_m_s / s)}, "
                                       f"{_fmt(limits.v_max_m_s / s)}]")
        altitude = r.number(a["altitude"], f"{f}.altitude") * s
        edge = a["target_edge"]
        fh = a["final_heading_deg"]
        if edge == "auto":
            if fh != "inward":
                raise r.fail(f"{f}.final_heading_deg", f"must be \"inward\" with target_edge "
                                                       f"= \"auto\", got {_show(fh)}")
        else:
            if isinstance(edge, bool) or not isinstance(edge, int):
                raise r.fail(f"{f}.target_edge", f"expected an integer edge index or "
                                                 f"\"auto\", got {_show(edge)}")
            if not 0 <= edge < n_edges:
                raise r.fail(f"{f}.target_edge", f"{edge} out of range: the target has edges "
                                                 f"0..{n_edges - 1}")
            if edge in seen_edges:
                raise r.fail(f"{f}.target_edge", f"edge {edge} already assigned to "
                                                 f"{seen_edges[edge]!r}: one aircraft per edge")
            seen_edges[edge] = ident
            e = _edge(target, edge)
            mid = ((e[0][0] + e[1][0]) / 2, (e[0][1] + e[1][1]) / 2)
            inward = inward_heading(target, edge)
            if fh == "inward":
                final = inward
            elif isinstance(fh, str):
                raise r.fail(f"{f}.final_heading_deg", f"expected degrees or \"inward\", got "
                                                       f"{_show(fh)}")
            else:
                final = math.radians(r.number(fh, f"{f}.final_heading_deg"))
                if math.cos(final - inward) <= 1e-6:
                    raise r.fail(f"{f}.final_heading_deg",
                                 f"{_fmt(fh)} does not point into the target across edge "
                                 f"{edge} (inward normal {math.degrees(inward) % 360:.1f})")
        p = Point(start)
        if not domain.contains(p):
            raise r.fail(f"{f}.start", f"({_fmt(start[0] / s)}, {_fmt(start[1] / s)}) is "
                                       "outside the domain")
        if keepouts.intersects(p):
            what = "a building footprint" if any(fp.intersects(p) for fp in footprints) \
                else "a building's safety offset"
            raise r.fail(f"{f}.start", f"({_fmt(start[0] / s)}, {_fmt(start[1] / s)}) is "
                                       f"inside {what}")
        if target.intersects(p):
            raise r.fail(f"{f}.start", f"({_fmt(start[0] / s)}, {_fmt(start[1] / s)}) is "
                                       "inside the target")
        if edge == "auto":
            out.append((f, Aircraft(ident, start, heading, speed, altitude, -1, ((0.0, 0.0),
                                    (0.0, 0.0)), (0.0, 0.0), 0.0, edge_auto=True)))
        else:
            if keepouts.intersects(Point(mid).buffer(1e-6)):
                raise r.fail(f"{f}.target_edge", f"arrival point ({_fmt(mid[0] / s)}, "
                                                 f"{_fmt(mid[1] / s)}) on edge {edge} is inside "
                                                 "a keep-out (building + offset)")
            if not domain.contains(LineString(e)):
                raise r.fail(f"{f}.target_edge", f"edge {edge} is outside the domain")
            out.append((f, Aircraft(ident, start, heading, speed, altitude, edge, e, mid,
                                    final)))
        if not _orbit_fits(start, heading, limits.min_turn_radius_m, domain, keepouts, target):
            warns.append(f"{r.path}: {f}.start: no orbit circle of radius "
                         f"{limits.min_turn_radius_m / s:.1f} {('ft' if s == FT else 'm')} "
                         f"through ({_fmt(start[0] / s)}, {_fmt(start[1] / s)}) fits in free "
                         f"space; {ident} cannot hold there")
    free = [k for k in range(n_edges) if k not in seen_edges
            and _edge_usable(target, k, domain, keepouts)]
    autos = [(f, a) for f, a in out if a.edge_auto]
    if len(autos) > len(free):
        f, a = autos[len(free)]
        raise r.fail(f"{f}.target_edge", f"\"auto\": no free edge left for {a.id} (the "
                                         "others are assigned, or their arrival points are "
                                         "inside a keep-out or outside the domain)")
    provisional = iter(free)
    return tuple(assign_edge(a, target, next(provisional)) if a.edge_auto else a
                 for _, a in out), warns


def auto_edges(scenario: Scenario) -> list[int]:
    """The target edges an aircraft with target_edge = "auto" may get: not taken by a fixed
    aircraft, arrival point clear of the keep-outs, edge inside the domain."""
    taken = {a.target_edge for a in scenario.aircraft if not a.edge_auto}
    return [k for k in range(len(scenario.target.exterior.coords) - 1) if k not in taken
            and _edge_usable(scenario.target, k, scenario.domain, scenario.keepout_union)]


def _edge_usable(target: Polygon, k: int, domain: Polygon, keepouts: BaseGeometry) -> bool:
    e = _edge(target, k)
    mid = ((e[0][0] + e[1][0]) / 2, (e[0][1] + e[1][1]) / 2)
    return not keepouts.intersects(Point(mid).buffer(1e-6)) and domain.contains(LineString(e))


def assign_edge(aircraft: Aircraft, target: Polygon, edge: int) -> Aircraft:
    """`aircraft` arriving at the middle of target edge `edge` along its inward normal."""
    import dataclasses

    e = _edge(target, edge)
    mid = ((e[0][0] + e[1][0]) / 2, (e[0][1] + e[1][1]) / 2)
    return dataclasses.replace(aircraft, target_edge=edge, edge_m=e, arrival_point_m=mid,
                               final_heading_rad=inward_heading(target, edge))


def orbit_centers(start: tuple[float, float], heading: float,
                  radius: float) -> dict[str, tuple[float, float]]:
    """Centres [m] of the left (ccw) and right (cw) turn circles tangent to a pose."""
    x, y = start
    return {
        "ccw": (x - radius * math.sin(heading), y + radius * math.cos(heading)),
        "cw": (x + radius * math.sin(heading), y - radius * math.cos(heading)),
    }


def _orbit_fits(start, heading, radius, domain, keepouts, target) -> bool:
    for c in orbit_centers(start, heading, radius).values():
        disk = Point(c).buffer(radius * (1 - 1e-9), quad_segs=32)
        if domain.contains(disk) and not disk.intersects(keepouts) and \
                not disk.intersects(target):
            return True
    return False
