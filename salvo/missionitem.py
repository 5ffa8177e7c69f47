"""The MAVLink mission item as a record, shared by both ends of the mission protocol: the
ground station (mavlink_bridge/) and the simulated vehicle (sim/). The pymavlink dialect
(ArduPilot's, MAVLink 2) is chosen here, once, for both."""

from __future__ import annotations

import os
from dataclasses import dataclass, fields

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink

#: MISSION_ITEM_INT fields carried as float32 on the wire.
_FLOAT32_FIELDS = ("param1", "param2", "param3", "param4", "z")
#: MAV_FRAMEs whose x/y are latitude/longitude in degE7.
GLOBAL_FRAMES = frozenset({
    mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})


def f32(value: float) -> float:
    """The value a float32 wire field carries (as a Python float)."""
    return float(np.float32(value))


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT: x/y are lat/lon in degE7 for global frames, z altitude [m].

    Params and z are stored as the float32 the wire carries, so an item read back from a
    vehicle or a file compares equal to the one that was built.
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = 0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            coerced = f32(value) if f.name in _FLOAT32_FIELDS else int(value)
            if coerced != value or type(coerced) is not type(value):
                object.__setattr__(self, f.name, coerced)

    def differences(self, other: MissionItem, *, ignore: tuple[str, ...] = ()) -> list[str]:
        """Names and values of the fields (except `ignore`) where `other` differs; a NaN
        param (MAVLink's 'unset') equals NaN."""
        def same(a, b):
            return a == b or (a != a and b != b)  # noqa: PLR0124 (NaN test)

        return [f"{f.name} {getattr(self, f.name)!r} != {getattr(other, f.name)!r}"
                for f in fields(self)
                if f.name not in ignore and not same(getattr(self, f.name),
                                                     getattr(other, f.name))]


def mission_item_message(item: MissionItem, target_system: int, target_component: int):
    """MissionItem → MAVLink_mission_item_int_message addressed to a vehicle."""
    return mavlink.MAVLink_mission_item_int_message(
        target_system, target_component, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4, item.x, item.y,
        item.z, item.mission_type)


def mission_item_from_message(msg) -> MissionItem:
    """MISSION_ITEM_INT message → MissionItem (float params as float32 round-trip)."""
    return MissionItem(
        seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
        autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2, param3=msg.param3,
        param4=msg.param4, x=msg.x, y=msg.y, z=msg.z,
        mission_type=getattr(msg, "mission_type", 0))
