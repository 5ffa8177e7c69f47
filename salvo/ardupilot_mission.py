"""What ArduPlane keeps of an uploaded mission item, and so what it sends back on download.

ArduPilot's AP_Mission does not keep MISSION_ITEM_INT: `mavlink_int_to_mission_cmd` packs each
item into a 15-byte record (command id, a 16-bit `p1`, and 12 bytes of content: either a
location — 24-bit altitude in cm, lat/lon degE7, one flag byte — or a per-command struct), and
`mission_cmd_to_mavlink_int` rebuilds an item from that record on download. A read-back
therefore differs from what was sent without anything being corrupted. This module is our own
model of that round trip (read from AP_Mission.cpp/.h and ArduPlane's commands_logic.cpp of
ArduPilot 4.6/4.7; ArduPlane build branches), one pure function of data:

* frames: a command with a location comes back in MAV_FRAME_GLOBAL (absolute, sent as
  GLOBAL / GLOBAL_INT / MISSION), GLOBAL_RELATIVE_ALT (sent as RELATIVE_ALT or its _INT) or
  GLOBAL_TERRAIN_ALT (terrain frames); every other command comes back in MAV_FRAME_GLOBAL
  (0) with x = y = z = 0 (the packet is zeroed).
* altitude: stored as int32(float32(z) · 100) centimetres (truncated), read back as
  float32(cm · 0.01).
* NAV_WAYPOINT (ArduPlane): p1 = acceptance radius (low byte) and pass-by distance (high
  byte), each a whole metre ≤ 255 (truncated); hold time (param1) and yaw (param4) are not
  kept: they come back 0.
* NAV_LOITER_TURNS: p1 = turns (low byte, truncated, ≤ 255; 0 < turns < 1 kept ×256 with a
  flag) and radius (high byte: whole metres ≤ 255, above 255 m radius/10 truncated with a
  flag, so read back in tens of metres, at most 2550 m); direction = sign of param3;
  param4 > 0 → 1 (cross-track from the exit); param2 (the heading-exit flag) is not kept —
  ArduPlane always exits on heading to the next waypoint (verify_loiter_heading).
* NAV_LOITER_TIME: p1 = whole seconds; only the direction of param3 is kept (param3 = ±1:
  the circle is WP_LOITER_RAD); param4 > 0 → 1.
* NAV_LOITER_UNLIM: p1 = |param3| whole metres (16 bit), sign = direction.
* NAV_TAKEOFF / NAV_LAND: p1 = param1 whole (pitch / abort altitude); LAND keeps the sign of
  param4 (±1).
* NAV_DELAY: seconds float; hour, minute, second uint8 (truncated; −1 wraps to 255 as on
  SITL x86-64 — C leaves it undefined — so "ignore the hour" does not survive a mission).
* DO_CHANGE_SPEED: speed type uint8, target speed float, throttle float; param4 lost.
* DO_JUMP: target uint16, repeat count int16.
* seq 0 is home: ArduPilot never stores the uploaded one and sends back its own home
  (MAV_FRAME_GLOBAL, altitude AMSL) — pass `home` to `stored_mission` to model that.
* every item comes back with autocontinue = 1; `current` marks the active item only.

Commands not listed are returned unchanged (not modelled, so compared exactly). Which NaN
params ArduPilot refuses (`sanity_check_params`) is not modelled: a NaN in a field that is not
kept comes back 0, one in a kept float field comes back NaN.

The items are any frozen dataclass with MISSION_ITEM_INT's field names (`seq`, `frame`,
`command`, `current`, `autocontinue`, `param1..4`, `x`, `y` degE7, `z` m, `mission_type`);
the result is of the same type (`dataclasses.replace`), so this module needs no MAVLink code.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TypeVar

import numpy as np

T = TypeVar("T")

# MAV_FRAME and MAV_CMD numbers (MAVLink common.xml), kept here so the ground layer needs no
# MAVLink library for this model.
FRAME_GLOBAL = 0
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_MISSION = 2
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAME_GLOBAL_TERRAIN_ALT = 10
FRAME_GLOBAL_TERRAIN_ALT_INT = 11
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
DO_JUMP = 177
DO_CHANGE_SPEED = 178

#: Frame an item with a location comes back in, by the frame it was sent in; a location
#: item in any other frame is refused (MAV_MISSION_UNSUPPORTED_FRAME).
LOCATION_FRAMES = {
    FRAME_MISSION: FRAME_GLOBAL, FRAME_GLOBAL: FRAME_GLOBAL, FRAME_GLOBAL_INT: FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT: FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_RELATIVE_ALT_INT: FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_GLOBAL_TERRAIN_ALT: FRAME_GLOBAL_TERRAIN_ALT,
    FRAME_GLOBAL_TERRAIN_ALT_INT: FRAME_GLOBAL_TERRAIN_ALT,
}
#: Modelled commands that carry a location (AP_Mission::stored_in_location).
LOCATION_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS,
                               NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF})
MODELLED_COMMANDS = LOCATION_COMMANDS | {NAV_DELAY, DO_JUMP, DO_CHANGE_SPEED}


class UnstorableItem(ValueError):
    """ArduPilot refuses this item; `result` is the MAV_MISSION_RESULT name it answers."""

    def __init__(self, seq: int, result: str, detail: str):
        self.result = result
        super().__init__(f"item {seq}: {result}: {detail}")


def _f32(v: float) -> float:
    return float(np.float32(v))


def _c_int(v: float, bits: int, signed: bool = False) -> int:
    """C conversion of a float to an integer field: truncation toward zero, then the low
    `bits` bits (what x86-64 SITL does for out-of-range values; NaN → 0)."""
    if not math.isfinite(v):
        return 0
    n = int(v) & ((1 << bits) - 1)
    if signed and n >= 1 << (bits - 1):
        n -= 1 << bits
    return n


def stored_altitude_m(z_m: float) -> float:
    """The altitude [m] a location keeps: whole centimetres of float32 arithmetic."""
    cm = _c_int(float(np.float32(z_m) * np.float32(100.0)), 32, signed=True)
    return _f32(np.float32(cm) * np.float32(0.01))


def loiter_turns_radius_m(radius_m: float) -> float:
    """The |radius| [m] NAV_LOITER_TURNS keeps of `radius_m`: whole metres up to 255 m, tens
    of metres above (truncated), at most 2550 m."""
    r = abs(radius_m) if math.isfinite(radius_m) else 0.0
    if r <= 255:
        return float(_c_int(r, 8))
    return 10.0 * _c_int(min(255.0, r * 0.1), 8)


def stored_item(item: T) -> T:
    """The item ArduPlane sends back after storing `item` (see the module docstring).
    Raises UnstorableItem for a location item in a frame ArduPilot refuses."""
    cmd = item.command
    if cmd not in MODELLED_COMMANDS:
        return item
    p = {"param1": 0.0, "param2": 0.0, "param3": 0.0, "param4": 0.0, "x": 0, "y": 0,
         "z": 0.0, "frame": FRAME_GLOBAL, "autocontinue": 1, "current": 0}
    p1, p2, p3, p4 = item.param1, item.param2, item.param3, item.param4
    if cmd in LOCATION_COMMANDS:
        frame = LOCATION_FRAMES.get(item.frame)
        if frame is None:
            raise UnstorableItem(item.seq, "MAV_MISSION_UNSUPPORTED_FRAME",
                                 f"frame {item.frame} for command {cmd}")
        p.update(frame=frame, x=item.x, y=item.y, z=stored_altitude_m(item.z))
    if cmd == NAV_WAYPOINT:
        p["param2"] = float(min(255, _c_int(p2, 16)))  # acceptance radius, whole metres
        p["param3"] = float(min(255, _c_int(p3, 16)))  # pass-by distance, whole metres
    elif cmd == NAV_LOITER_TURNS:
        turns, fraction = p1, False
        if 0 < turns < 1:
            turns, fraction = _f32(turns * 256.0), True
        low = _c_int(min(255.0, turns), 16)
        out_turns, out_r = float(low & 0xFF), loiter_turns_radius_m(p3)
        if p3 < 0:
            out_r = -out_r
        if fraction:
            out_turns = _f32(out_turns / 256.0)
        p.update(param1=out_turns, param3=out_r, param4=float(p4 > 0))
    elif cmd == NAV_LOITER_TIME:
        p.update(param1=float(_c_int(p1, 16)), param3=-1.0 if p3 < 0 else 1.0,
                 param4=float(p4 > 0))
    elif cmd == NAV_LOITER_UNLIM:
        r = float(_c_int(abs(p3), 16))
        p["param3"] = -r if p3 < 0 else r
    elif cmd == NAV_TAKEOFF:
        p["param1"] = float(_c_int(p1, 16))
    elif cmd == NAV_LAND:
        p.update(param1=float(_c_int(p1, 16)),
                 param4=-1.0 if math.isfinite(p4) and p4 < 0 else 1.0)
    elif cmd == NAV_DELAY:
        p.update(param1=p1, param2=float(_c_int(p2, 8)), param3=float(_c_int(p3, 8)),
                 param4=float(_c_int(p4, 8)))
    elif cmd == DO_CHANGE_SPEED:
        p.update(param1=float(_c_int(p1, 8)), param2=p2, param3=p3)
    elif cmd == DO_JUMP:
        p.update(param1=float(_c_int(p1, 16)), param2=float(_c_int(p2, 16, signed=True)))
    return dataclasses.replace(item, **p)


def home_item(template: T, *, lat_e7: int, lon_e7: int, alt_amsl_m: float) -> T:
    """Seq 0 as ArduPilot sends it back: its own home, MAV_FRAME_GLOBAL, altitude AMSL [m]."""
    return dataclasses.replace(
        template, seq=0, frame=FRAME_GLOBAL, command=NAV_WAYPOINT, current=0, autocontinue=1,
        param1=0.0, param2=0.0, param3=0.0, param4=0.0, x=lat_e7, y=lon_e7,
        z=stored_altitude_m(alt_amsl_m))


def stored_mission(items, *, home: tuple[int, int, float] | None = None) -> tuple:
    """Every item as ArduPlane sends it back. With `home` = (lat degE7, lon degE7, alt AMSL
    [m]) seq 0 is replaced by that home, as the vehicle does; without it seq 0 is modelled
    like any other item."""
    out = [stored_item(i) for i in items]
    if home is not None and out:
        out[0] = home_item(items[0], lat_e7=home[0], lon_e7=home[1], alt_amsl_m=home[2])
    return tuple(out)


def identity(item: T) -> T:
    """The stored form for a dialect whose autopilot's storage we do not model: as sent."""
    return item


#: Mission dialect → the model of what its autopilot stores of an item.
STORAGE_MODELS = {"ardupilot": stored_item, "px4": identity, "generic": identity}
