"""File stage: missions as QGC WPL 110 (`.waypoints`) and QGroundControl `.plan`, setpoint
streams as CSV — readers and writers with an exact round trip, written atomically.

On disk both mission formats carry the float-coordinate frames MAVProxy, Mission Planner and
QGroundControl expect (MAV_FRAME_GLOBAL_RELATIVE_ALT = 3 etc.), latitude/longitude in degrees
with 7 decimals; in records items are MISSION_ITEM_INT (frame 6 etc., degE7). Floats are written
as the shortest text that reads back to the same float32, so the same mission gives
byte-identical files.

`.plan`: QGC puts the ArduPilot home in `plannedHomePosition`, not in `items`; the reader
rebuilds the home item for firmwareType ArduPilot (3). For px4 (12) / generic (0) missions
`plannedHomePosition` is the hold point at altitude 0 and is not an item. `.plan` does not
store `current`: the reader marks seq 0 current, as the mission builder does.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import fields
from pathlib import Path

import numpy as np

from mavlink_bridge.stream import KINDS, Setpoint, SetpointStream
from mavlink_bridge.wire import GLOBAL_FRAMES, MissionItem, mavlink
from salvo import atomic
from salvo.errors import SalvoError

WPL_HEADER = "QGC WPL 110"
#: MISSION_ITEM_INT frame → the float frame written to files (and back).
_TO_FILE_FRAME = {
    mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}
_FROM_FILE_FRAME = {v: k for k, v in _TO_FILE_FRAME.items() if v != mavlink.MAV_FRAME_GLOBAL}
DIALECT_FIRMWARE = {"ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    "px4": mavlink.MAV_AUTOPILOT_PX4, "generic": mavlink.MAV_AUTOPILOT_GENERIC}
FIRMWARE_DIALECT = {v: k for k, v in DIALECT_FIRMWARE.items()}
STREAM_COLUMNS = ("t_s", "lat_e7", "lon_e7", "alt_m", "vn_m_s", "ve_m_s", "vd_m_s", "yaw_rad",
                  "yaw_rate_rad_s")
#: Decimals per stream column (ints have none).
_STREAM_DECIMALS = {"t_s": 3, "alt_m": 3, "vn_m_s": 3, "ve_m_s": 3, "vd_m_s": 3, "yaw_rad": 6,
                    "yaw_rate_rad_s": 6}


class MissionFileError(SalvoError):
    """A mission or stream file is malformed; the message names the file and the line/item."""

    def __init__(self, path: str, where: str, message: str):
        super().__init__(f"{path}: {where}: {message}")


def write_atomic(path: str | Path, text: str) -> Path:
    """Write `text` (UTF-8) with `salvo.atomic.write_atomic`; returns the path."""
    atomic.write_atomic(Path(path), text)
    return Path(path)


def _f32_text(value: float) -> str:
    """Shortest decimal text that reads back to the same float32."""
    return np.format_float_positional(np.float32(value), unique=True, trim="-")


def _coord_text(item: MissionItem, value: int) -> str:
    return f"{value / 1e7:.7f}" if item.frame in GLOBAL_FRAMES else str(value)


#: Ranges of the MISSION_ITEM_INT integer fields (their wire types).
_INT_RANGES = {"seq": (0, 2**16 - 1), "current": (0, 255), "frame": (0, 255),
               "command": (0, 2**16 - 1), "autocontinue": (0, 255), "x": (-2**31, 2**31 - 1),
               "y": (-2**31, 2**31 - 1)}
_F32_MAX = float(np.finfo(np.float32).max)


def _checked_item(source: str, where: str, *, seq, current, frame, command, autocontinue,
                  params, x, y, z) -> MissionItem:
    """A MissionItem from file values, or MissionFileError naming the field: integers must be
    integers in their wire range, params float32 or NaN (MAVLink's 'unset'), z a finite
    float32; x/y are degrees for global frames (scaled to degE7), else integers."""
    def bad(name, value, why):
        return MissionFileError(source, where, f"{name} {_short(value)}: {why}")

    ints = {"seq": seq, "current": current, "frame": frame, "command": command,
            "autocontinue": autocontinue}
    for name, value in ints.items():
        if isinstance(value, bool) and name in ("autocontinue", "current"):
            ints[name] = value = int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise bad(name, value, "not an integer")
    frame = _FROM_FILE_FRAME.get(ints["frame"], ints["frame"])
    floats = {"param1": params[0], "param2": params[1], "param3": params[2],
              "param4": params[3], "z": z}
    for name, value in floats.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad(name, value, "not a number")
        if abs(value) > _F32_MAX or (name == "z" and math.isnan(value)):  # int-safe order
            raise bad(name, value, "not a finite float32")
        floats[name] = float(value)
    coords = {}
    for name, value in (("x", x), ("y", y)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                isinstance(value, float) and not math.isfinite(value):
            raise bad(name, value, "not a finite number")
        if abs(value) >= 2**31:
            raise bad(name, value, "out of range")
        if frame in GLOBAL_FRAMES:
            value = value * 1e7
        elif value != int(value):
            raise bad(name, value, f"not an integer (frame {ints['frame']} is not global)")
        if not _INT_RANGES[name][0] <= value <= _INT_RANGES[name][1]:
            raise bad(name, value, "out of range")
        coords[name] = round(value)
    for name, value in ints.items():
        lo, hi = _INT_RANGES[name]
        if not lo <= value <= hi:
            raise bad(name, value, f"outside {lo}..{hi}")
    return MissionItem(seq=seq, current=ints["current"], frame=frame, command=command,
                       autocontinue=ints["autocontinue"], x=coords["x"], y=coords["y"],
                       **floats)


# --- QGC WPL 110 ----------------------------------------------------------------------------


def waypoints_text(items: tuple[MissionItem, ...]) -> str:
    """QGC WPL 110 text: seq current frame command p1-p4 lat lon alt autocontinue, tab-separated."""
    lines = [WPL_HEADER]
    for it in items:
        cols = [it.seq, it.current, _TO_FILE_FRAME.get(it.frame, it.frame), it.command,
                *(_f32_text(p) for p in (it.param1, it.param2, it.param3, it.param4)),
                _coord_text(it, it.x), _coord_text(it, it.y), _f32_text(it.z), it.autocontinue]
        lines.append("\t".join(str(c) for c in cols))
    return "\n".join(lines) + "\n"


def parse_waypoints(text: str, *, source: str = "<waypoints>") -> tuple[MissionItem, ...]:
    """QGC WPL 110 text → items."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        raise MissionFileError(source, "line 1", f"expected header {WPL_HEADER!r}")
    items = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cols = line.split("\t") if "\t" in line else line.split()
        if len(cols) != 12:
            raise MissionFileError(source, f"line {n}", f"expected 12 columns, got {len(cols)}")
        try:
            ints = [int(cols[k]) for k in (0, 1, 2, 3, 11)]
            reals = [float(cols[k]) for k in range(4, 11)]
        except ValueError as exc:
            raise MissionFileError(source, f"line {n}", f"bad number: {exc}") from None
        items.append(_checked_item(source, f"line {n}", seq=ints[0], current=ints[1],
                                   frame=ints[2], command=ints[3], autocontinue=ints[4],
                                   params=reals[:4], x=reals[4], y=reals[5], z=reals[6]))
    _check_seq(items, source)
    return tuple(items)


def _check_seq(items, source):
    for k, it in enumerate(items):
        if it.seq != k:
            raise MissionFileError(source, f"item {k}", f"seq {it.seq}, expected {k}")


def write_waypoints(path: str | Path, items: tuple[MissionItem, ...]) -> Path:
    """Write a `.waypoints` file atomically."""
    return write_atomic(path, waypoints_text(items))


def read_waypoints(path: str | Path) -> tuple[MissionItem, ...]:
    """Read a `.waypoints` file."""
    return parse_waypoints(_read(path), source=str(path))


# --- QGroundControl .plan -------------------------------------------------------------------


def plan_text(items: tuple[MissionItem, ...], *, dialect: str,
              geofence: dict | None = None) -> str:
    """QGroundControl .plan JSON (fileType "Plan", version 1, mission version 2); `geofence`
    is its `geoFence` object (`mavlink_bridge.fence.qgc_geofence`), empty by default."""
    has_home = dialect == "ardupilot"
    body = items[1:] if has_home else items
    anchor = items[0] if has_home else next(i for i in items if i.frame in GLOBAL_FRAMES)
    home = [anchor.x / 1e7, anchor.y / 1e7, float(_f32_text(anchor.z)) if has_home else 0.0]
    speeds = [i.param2 for i in items if i.command == mavlink.MAV_CMD_DO_CHANGE_SPEED]
    doc = {
        "fileType": "Plan",
        "geoFence": geofence or {"circles": [], "polygons": [], "version": 2},
        "groundStation": "salvo",
        "mission": {
            "cruiseSpeed": float(_f32_text(speeds[0])) if speeds else 15.0,
            "firmwareType": DIALECT_FIRMWARE[dialect],
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": [_plan_item(i) for i in body],
            "plannedHomePosition": home,
            "vehicleType": mavlink.MAV_TYPE_FIXED_WING,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return json.dumps(doc, indent=4) + "\n"


def _plan_item(it: MissionItem) -> dict:
    is_global = it.frame in GLOBAL_FRAMES
    out = {"autoContinue": bool(it.autocontinue), "command": it.command,
           "doJumpId": it.seq + 1, "frame": _TO_FILE_FRAME.get(it.frame, it.frame),
           "params": [None if np.isnan(p) else float(_f32_text(p))  # QGC writes NaN as null
                      for p in (it.param1, it.param2, it.param3, it.param4)]
           + [it.x / 1e7 if is_global else it.x, it.y / 1e7 if is_global else it.y,
              float(_f32_text(it.z))],
           "type": "SimpleItem"}
    if is_global:
        out.update({"AMSLAltAboveTerrain": None, "Altitude": out["params"][6],
                    "AltitudeMode": 1})
    return out


def _member(source: str, where: str, obj, key: str, kind: type | tuple[type, ...]):
    """obj[key] checked to be a `kind`, else MissionFileError naming `where`.`key`."""
    if not isinstance(obj, dict):
        raise MissionFileError(source, where, f"expected an object, got {type(obj).__name__}")
    if key not in obj:
        raise MissionFileError(source, f"{where}.{key}", "missing")
    value = obj[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and bool not in
                                       (kind if isinstance(kind, tuple) else (kind,))):
        raise MissionFileError(source, f"{where}.{key}", f"unexpected {type(value).__name__} "
                                                         f"{_short(value)}")
    return value


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def parse_plan_file(text: str, *,
                    source: str = "<plan>") -> tuple[str, tuple[MissionItem, ...]]:
    """QGroundControl .plan JSON → (dialect, items). Params written as null (QGC's NaN) read
    back as NaN; every field is type- and range-checked (MissionFileError names it)."""
    try:
        doc = json.loads(text)
    except (json.JSONDecodeError, RecursionError, ValueError) as exc:
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MissionFileError(source, "file", f"not JSON: {detail}") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan" or doc.get("version") != 1 \
            or isinstance(doc.get("version"), bool):
        raise MissionFileError(source, "fileType", "not a QGC Plan file version 1")
    mission = _member(source, "file", doc, "mission", dict)
    firmware = _member(source, "mission", mission, "firmwareType", int)
    dialect = FIRMWARE_DIALECT.get(firmware, "generic")
    items = []
    if dialect == "ardupilot":
        home = _member(source, "mission", mission, "plannedHomePosition", list)
        if len(home) != 3:
            raise MissionFileError(source, "mission.plannedHomePosition",
                                   f"expected [lat, lon, alt], got {len(home)} values")
        items.append(_checked_item(source, "mission.plannedHomePosition", seq=0, current=1,
                                   frame=mavlink.MAV_FRAME_GLOBAL,
                                   command=mavlink.MAV_CMD_NAV_WAYPOINT, autocontinue=1,
                                   params=(0.0,) * 4, x=home[0], y=home[1], z=home[2]))
    for k, raw in enumerate(_member(source, "mission", mission, "items", list)):
        where = f"item {k}"
        kind = _member(source, where, raw, "type", str)
        if kind != "SimpleItem":
            raise MissionFileError(source, where, f"unsupported type {_short(kind)}")
        p = _member(source, where, raw, "params", list)
        if len(p) != 7:
            raise MissionFileError(source, f"{where}.params", f"expected 7 values, got {len(p)}")
        items.append(_checked_item(
            source, where, seq=len(items), current=int(not items),
            frame=_member(source, where, raw, "frame", int),
            command=_member(source, where, raw, "command", int),
            autocontinue=_member(source, where, raw, "autoContinue", (bool, int)),
            params=[math.nan if v is None else v for v in p[:4]], x=p[4], y=p[5], z=p[6]))
    return dialect, tuple(items)


def write_plan_file(path: str | Path, items: tuple[MissionItem, ...], *, dialect: str,
                    geofence: dict | None = None) -> Path:
    """Write a QGC `.plan` file atomically."""
    return write_atomic(path, plan_text(items, dialect=dialect, geofence=geofence))


def read_plan_geofence(path: str | Path) -> list[tuple[bool, list[tuple[float, float]]]]:
    """The `geoFence` polygons of a QGC `.plan` file: (inclusion, [(lat, lon), ...])."""
    source = str(path)
    try:
        doc = json.loads(_read(path))
    except (json.JSONDecodeError, RecursionError, ValueError) as exc:
        raise MissionFileError(source, "file", f"not JSON: {exc}") from None
    fence = _member(source, "file", doc, "geoFence", dict)
    out = []
    for k, poly in enumerate(_member(source, "geoFence", fence, "polygons", list)):
        where = f"geoFence.polygons[{k}]"
        inclusion = _member(source, where, poly, "inclusion", bool)
        pts = _member(source, where, poly, "polygon", list)
        if len(pts) < 3 or not all(isinstance(q, list) and len(q) == 2 and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in q) for q in pts):
            raise MissionFileError(source, f"{where}.polygon", "expected >= 3 [lat, lon] pairs")
        out.append((inclusion, [(float(a), float(b)) for a, b in pts]))
    return out


def read_plan_file(path: str | Path) -> tuple[str, tuple[MissionItem, ...]]:
    """Read a QGC `.plan` file → (dialect, items)."""
    return parse_plan_file(_read(path), source=str(path))


# --- setpoint stream CSV --------------------------------------------------------------------


def stream_text(stream: SetpointStream) -> str:
    """CSV: a `# salvo stream` comment line (aircraft, kind, rate), a header, one row each."""
    out = io.StringIO()
    out.write(f"# salvo stream aircraft={stream.aircraft_id} kind={stream.kind} "
              f"rate_hz={stream.rate_hz!r}\n")
    w = csv.writer(out, lineterminator="\n")
    w.writerow(STREAM_COLUMNS)
    for sp in stream.setpoints:
        w.writerow(_stream_cell(name, getattr(sp, name)) for name in STREAM_COLUMNS)
    return out.getvalue()


def _stream_cell(name: str, value) -> str:
    digits = _STREAM_DECIMALS.get(name)
    return str(value) if digits is None else f"{value:.{digits}f}"


def parse_stream(text: str, *, source: str = "<stream>") -> SetpointStream:
    """Stream CSV → SetpointStream."""
    lines = text.splitlines()
    meta = dict(kv.split("=", 1) for kv in lines[0].split()[3:]) if lines else {}
    if not lines or not lines[0].startswith("# salvo stream") or \
            set(meta) != {"aircraft", "kind", "rate_hz"} or meta["kind"] not in KINDS:
        raise MissionFileError(source, "line 1", "expected '# salvo stream aircraft=.. kind=.. "
                                                 "rate_hz=..'")
    rows = list(csv.reader(lines[1:]))
    if not rows or tuple(rows[0]) != STREAM_COLUMNS:
        raise MissionFileError(source, "line 2", f"expected header {','.join(STREAM_COLUMNS)}")
    types = {f.name: f.type for f in fields(Setpoint)}
    setpoints = []
    for n, row in enumerate(rows[1:], start=3):
        try:
            values = {name: int(cell) if types[name] == "int" else float(cell)
                      for name, cell in zip(STREAM_COLUMNS, row, strict=True)}
        except ValueError as exc:
            raise MissionFileError(source, f"line {n}", f"bad row: {exc}") from None
        setpoints.append(Setpoint(**values))
    return SetpointStream(aircraft_id=meta["aircraft"], kind=meta["kind"],
                          rate_hz=float(meta["rate_hz"]), setpoints=tuple(setpoints))


def write_stream(path: str | Path, stream: SetpointStream) -> Path:
    """Write a stream CSV atomically."""
    return write_atomic(path, stream_text(stream))


def read_stream(path: str | Path) -> SetpointStream:
    """Read a stream CSV."""
    return parse_stream(_read(path), source=str(path))


def _read(path: str | Path) -> str:
    try:
        return Path(path).read_text(encoding="utf-8-sig")  # a BOM is tolerated
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionFileError(str(path), "file", f"cannot read: {exc}") from None
