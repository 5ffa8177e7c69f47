"""The one translation point between typed records and pymavlink messages (MAVLink 2).

Every module that sends or parses MAVLink goes through the records and functions here.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT: x/y are lat/lon in degE7 for global frames, z altitude [m]."""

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
