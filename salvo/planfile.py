"""Plan-file stage: the one plan.json record (schema `salvo.plan` v1, docs/plan_schema.md).

Read and validated into a typed `Plan` (SI units, math headings, local x/y east/north of the
origin) by every consumer — the bridge, the closed loop, the verdict, the figures; written by
`dumps_plan_doc` with the file's fixed rounding and key order, so equal plans are equal bytes
(the planner maps its own records to the document, planner/planjson.py)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from salvo.errors import SalvoError
from salvo.history import StateHistory
from salvo.scenario import Origin

SCHEMA = "salvo.plan"
VERSION = 1
#: Slowest accepted trajectory sampling: 10 Hz (with float rounding slack) [s].
MAX_SAMPLE_INTERVAL_S = 0.1 + 1e-6
#: How far the trajectory may start from the declared start pose [m].
START_TOLERANCE_M = 0.5
_TRAJECTORY_KEYS = ("t_s", "x_m", "y_m", "heading_rad", "speed_m_s")
#: Decimals the file keeps for lengths [m] (1 µm) and for every other value.
LENGTH_DECIMALS, VALUE_DECIMALS = 6, 9


def rounded(x, decimals: int = VALUE_DECIMALS) -> np.ndarray:
    """`x` rounded as the file stores it; -0.0 becomes 0.0."""
    return np.round(np.asarray(x, dtype=float), decimals) + 0.0


def dumps_plan_doc(doc: dict) -> str:
    """plan.json text of a (rounded) document: sorted keys, no spaces, no NaN, one line."""
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False) + "\n"


class PlanFileError(SalvoError):
    """plan.json is malformed; the message names the file, the field and the problem."""

    def __init__(self, path: str, field: str, message: str):
        self.path = path
        self.field = field
        super().__init__(f"{path}: {field}: {message}")


@dataclass(frozen=True, eq=False)
class Trajectory(StateHistory):
    """Planned time series (orbit then transit), read-only arrays: the state history (t from
    the common release, heading unwrapped) plus speed [m/s], heading rate [rad/s] and phase
    (0 = orbit, i >= 1 transit corridor triangle)."""

    speed_m_s: np.ndarray
    heading_rate_rad_s: np.ndarray
    phase: np.ndarray


@dataclass(frozen=True)
class Orbit:
    """The holding orbit flown from the start pose: whole `count` circles through it in
    `time_s` [s], centre [m], radius [m], direction "ccw" (left turns) or "cw", speed [m/s].
    One record for the planner's schedule and the plan file's readers."""

    count: int
    time_s: float
    center_m: tuple[float, float]
    radius_m: float
    direction: str
    speed_m_s: float


@dataclass(frozen=True)
class TargetEdge:
    """The target edge an aircraft arrives on: edge `index` of the target polygon, from a_m to
    b_m [m]."""

    index: int
    a_m: tuple[float, float]
    b_m: tuple[float, float]


@dataclass(frozen=True)
class PlanAircraft:
    """One aircraft's plan: start pose at t = 0, orbit, trajectory, arrival on its edge."""

    id: str
    altitude_m: float
    start_m: tuple[float, float]
    start_heading_rad: float
    start_speed_m_s: float
    target_edge: TargetEdge
    arrival_point_m: tuple[float, float]
    arrival_heading_rad: float
    arrival_time_s: float
    orbit: Orbit
    trajectory: Trajectory


@dataclass(frozen=True)
class SpeedLimits:
    """Airframe speed limits [m/s] and heading-rate limit [rad/s] the plan was made with."""

    v_min_m_s: float
    v_max_m_s: float
    heading_rate_max_rad_s: float

    @property
    def min_turn_radius_m(self) -> float:
        """The plan's tightest turn, R = v_max / θ̇max [m]."""
        return self.v_max_m_s / self.heading_rate_max_rad_s


@dataclass(frozen=True, eq=False)
class Geometry:
    """The scenario's polygons as plan.json carries them (local x/y [m], exterior rings
    without the closing vertex, each an (N, 2) array): the domain, the target, the raw
    building footprints and the keep-outs (footprints grown by the plan's
    `building_offset_m`)."""

    domain_m: np.ndarray
    target_m: np.ndarray
    footprints_m: tuple[np.ndarray, ...]
    keepouts_m: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class Plan:
    """A validated plan: origin, limits, per-aircraft plans, the building offset [m] it keeps
    and (plans since the fence export) the scenario's polygons."""

    source: str
    stage: str
    scenario_name: str
    arrival_time_s: float
    origin: Origin
    limits: SpeedLimits
    aircraft: tuple[PlanAircraft, ...]
    building_offset_m: float = 0.0
    geometry: Geometry | None = None

    def by_id(self, aircraft_id: str) -> PlanAircraft:
        """The aircraft called `aircraft_id`; PlanFileError if absent."""
        for a in self.aircraft:
            if a.id == aircraft_id:
                return a
        raise PlanFileError(self.source, "aircraft", f"no aircraft {aircraft_id!r} (have "
                            f"{', '.join(a.id for a in self.aircraft)})")


def load_plan(path: str | Path) -> Plan:
    """Read and validate plan.json; raise PlanFileError naming file and field."""
    shown = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise PlanFileError(shown, "file", f"cannot read: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PlanFileError(shown, "file", f"not JSON: {exc}") from None
    return parse_plan(data, source=shown)


def parse_plan(data: Any, *, source: str = "<plan>") -> Plan:
    """Validate a parsed plan.json document into a `Plan`."""
    r = _Reader(source)
    r.table(data, "", ("schema", "version", "aircraft", "scenario", "arrival_time_s"))
    if data["schema"] != SCHEMA or data["version"] != VERSION:
        raise r.fail("schema", f"expected {SCHEMA!r} version {VERSION}, got "
                               f"{data['schema']!r} version {data['version']!r}")
    sc = r.table(data["scenario"], "scenario", ("origin", "limits"))
    org = r.table(sc["origin"], "scenario.origin", ("lat_deg", "lon_deg", "alt_m"))
    origin = Origin(*(r.number(org[k], f"scenario.origin.{k}")
                      for k in ("lat_deg", "lon_deg", "alt_m")))
    names = ("v_min_m_s", "v_max_m_s", "heading_rate_max_rad_s")
    lim = r.table(sc["limits"], "scenario.limits", names)
    limits = SpeedLimits(*(r.number(lim[k], f"scenario.limits.{k}") for k in names))
    if not isinstance(data["aircraft"], list) or not data["aircraft"]:
        raise r.fail("aircraft", "expected a non-empty list")
    aircraft = tuple(_aircraft(r, a, f"aircraft[{i}]") for i, a in enumerate(data["aircraft"]))
    ids = [a.id for a in aircraft]
    if len(set(ids)) != len(ids):
        raise r.fail("aircraft", f"duplicate aircraft ids in {ids}")
    offset = r.number(sc.get("building_offset_m", 0.0), "scenario.building_offset_m")
    if offset < 0:
        raise r.fail("scenario.building_offset_m", f"must be >= 0, got {offset!r}")
    return Plan(source=source, stage=str(data.get("stage", "seed")),
                scenario_name=str(sc.get("name", "")),
                arrival_time_s=r.number(data["arrival_time_s"], "arrival_time_s"),
                origin=origin, limits=limits, aircraft=aircraft, building_offset_m=offset,
                geometry=_geometry(r, sc))


def _geometry(r: _Reader, sc: dict) -> Geometry | None:
    """The optional scenario polygons (plans written before they were added have none)."""
    if "domain_m" not in sc:
        return None
    r.table(sc, "scenario", ("target_m", "footprints_m", "keepouts_m"))
    for key in ("footprints_m", "keepouts_m"):
        if not isinstance(sc[key], list):
            raise r.fail(f"scenario.{key}", "expected a list of polygons")
    if len(sc["footprints_m"]) != len(sc["keepouts_m"]):
        raise r.fail("scenario.keepouts_m", f"{len(sc['keepouts_m'])} keep-outs for "
                                            f"{len(sc['footprints_m'])} footprints")
    return Geometry(
        domain_m=r.ring(sc["domain_m"], "scenario.domain_m"),
        target_m=r.ring(sc["target_m"], "scenario.target_m"),
        footprints_m=tuple(r.ring(p, f"scenario.footprints_m[{i}]")
                           for i, p in enumerate(sc["footprints_m"])),
        keepouts_m=tuple(r.ring(p, f"scenario.keepouts_m[{i}]")
                         for i, p in enumerate(sc["keepouts_m"])))


def _aircraft(r: _Reader, a: Any, f: str) -> PlanAircraft:
    r.table(a, f, ("id", "altitude_m", "start", "target_edge", "arrival_point_m",
                   "arrival_heading_rad", "arrival_time_s", "orbit", "trajectory"))
    ident = a["id"]
    if not isinstance(ident, str) or not ident:
        raise r.fail(f"{f}.id", f"expected a non-empty string, got {ident!r}")
    st = r.table(a["start"], f"{f}.start", ("x_m", "y_m", "heading_rad", "speed_m_s"))
    te = r.table(a["target_edge"], f"{f}.target_edge", ("index", "a_m", "b_m"))
    index = te["index"]
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise r.fail(f"{f}.target_edge.index", f"expected an edge number >= 0, got {index!r}")
    edge = TargetEdge(index, r.point(te["a_m"], f"{f}.target_edge.a_m"),
                      r.point(te["b_m"], f"{f}.target_edge.b_m"))
    if edge.a_m == edge.b_m:
        raise r.fail(f"{f}.target_edge", f"a_m and b_m are the same point {list(edge.a_m)}")
    ob = r.table(a["orbit"], f"{f}.orbit",
                 ("count", "time_s", "center_m", "radius_m", "direction", "speed_m_s"))
    count = ob["count"]
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise r.fail(f"{f}.orbit.count", f"expected a whole number of turns >= 0, got {count!r}")
    # "none": no orbit circle fits at the start (then the count is 0)
    allowed = ("ccw", "cw") if count else ("ccw", "cw", "none")
    if ob["direction"] not in allowed:
        raise r.fail(f"{f}.orbit.direction", f"expected {' or '.join(map(repr, allowed))}, "
                                             f"got {ob['direction']!r}")
    orbit = Orbit(count=count, time_s=r.number(ob["time_s"], f"{f}.orbit.time_s"),
                  center_m=r.point(ob["center_m"], f"{f}.orbit.center_m"),
                  radius_m=r.number(ob["radius_m"], f"{f}.orbit.radius_m"),
                  direction=ob["direction"],
                  speed_m_s=r.number(ob["speed_m_s"], f"{f}.orbit.speed_m_s"))
    if count and (orbit.radius_m <= 0 or orbit.speed_m_s <= 0 or orbit.time_s <= 0):
        raise r.fail(f"{f}.orbit", "an orbit with turns needs positive radius, speed and time")
    traj = _trajectory(r, a["trajectory"], f"{f}.trajectory")
    start = (r.number(st["x_m"], f"{f}.start.x_m"), r.number(st["y_m"], f"{f}.start.y_m"))
    offset = math.hypot(traj.x_m[0] - start[0], traj.y_m[0] - start[1])
    if offset > START_TOLERANCE_M:
        raise r.fail(f"{f}.trajectory", f"starts {offset:.2f} m from the start pose "
                                        f"(tolerance {START_TOLERANCE_M} m)")
    arrival_time = r.number(a["arrival_time_s"], f"{f}.arrival_time_s")
    if abs(traj.t_s[-1] - arrival_time) > 1e-6:
        raise r.fail(f"{f}.trajectory.t_s", f"ends at {traj.t_s[-1]:.6f} s, not at the arrival "
                                            f"time {arrival_time:.6f} s")
    if not orbit.time_s <= arrival_time:
        raise r.fail(f"{f}.orbit.time_s", f"{orbit.time_s} s exceeds the arrival time")
    return PlanAircraft(
        id=ident, altitude_m=r.number(a["altitude_m"], f"{f}.altitude_m"), start_m=start,
        start_heading_rad=r.number(st["heading_rad"], f"{f}.start.heading_rad"),
        start_speed_m_s=r.number(st["speed_m_s"], f"{f}.start.speed_m_s"), target_edge=edge,
        arrival_point_m=r.point(a["arrival_point_m"], f"{f}.arrival_point_m"),
        arrival_heading_rad=r.number(a["arrival_heading_rad"], f"{f}.arrival_heading_rad"),
        arrival_time_s=arrival_time, orbit=orbit, trajectory=traj)


def _trajectory(r: _Reader, tr: Any, f: str) -> Trajectory:
    r.table(tr, f, _TRAJECTORY_KEYS)
    cols = {k: r.array(tr[k], f"{f}.{k}") for k in _TRAJECTORY_KEYS}
    n = len(cols["t_s"])
    for key in ("heading_rate_rad_s", "phase"):
        cols[key] = r.array(tr[key], f"{f}.{key}") if key in tr else np.zeros(n)
    for key, col in cols.items():
        if len(col) != n:
            raise r.fail(f"{f}.{key}", f"has {len(col)} samples, t_s has {n}")
    t = cols["t_s"]
    if n < 2 or abs(t[0]) > 1e-9:
        raise r.fail(f"{f}.t_s", "needs at least 2 samples starting at t = 0")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise r.fail(f"{f}.t_s", f"not strictly increasing at sample {k + 1}")
    if np.max(dt) > MAX_SAMPLE_INTERVAL_S:
        k = int(np.argmax(dt))
        raise r.fail(f"{f}.t_s", f"gap of {dt[k]:.3f} s after sample {k} (needs >= 10 Hz)")
    if np.any(cols["speed_m_s"] <= 0):
        raise r.fail(f"{f}.speed_m_s", "speeds must be positive")
    for col in cols.values():
        col.setflags(write=False)
    return Trajectory(**cols)


class _Reader:
    """Field access with errors naming the file and the field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, field: str, message: str) -> PlanFileError:
        return PlanFileError(self.source, field or "document", message)

    def table(self, data: Any, field: str, required: tuple[str, ...]) -> dict:
        if not isinstance(data, dict):
            raise self.fail(field, f"expected an object, got {type(data).__name__}")
        for key in required:
            if key not in data:
                raise self.fail(f"{field}.{key}" if field else key, "missing required field")
        return data

    def number(self, value: Any, field: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            raise self.fail(field, f"expected a finite number, got {value!r}")
        return float(value)

    def point(self, value: Any, field: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(field, f"expected [x, y], got {value!r}")
        return self.number(value[0], f"{field}[0]"), self.number(value[1], f"{field}[1]")

    def ring(self, value: Any, field: str) -> np.ndarray:
        """A polygon ring [[x, y], ...] of at least 3 finite points → (N, 2) read-only."""
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(field, "expected a list of [x, y] points") from None
        if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 3 or not np.all(np.isfinite(arr)):
            raise self.fail(field, "expected at least 3 finite [x, y] points")
        arr.setflags(write=False)
        return arr

    def array(self, value: Any, field: str) -> np.ndarray:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(field, "expected a list of numbers") from None
        if arr.ndim != 1 or not np.all(np.isfinite(arr)):
            raise self.fail(field, "expected a flat list of finite numbers")
        return arr
