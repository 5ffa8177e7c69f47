"""The one translation point between typed records and pymavlink messages (MAVLink 2).

Every module that sends or parses MAVLink goes through the records and functions here:
`*_message` functions build pymavlink messages from records, `decode` turns a received
message into a record (or None for messages the bridge does not use).
"""

from __future__ import annotations

from dataclasses import dataclass

from salvo.geodesy import deg_e7, enu_to_geodetic
from salvo.missionitem import (  # noqa: F401 (the bridge's wire vocabulary, re-exported)
    GLOBAL_FRAMES,
    MissionItem,
    f32,
    mavlink,
    mavutil,
    mission_item_from_message,
    mission_item_message,
    same_value,
)


def result_name(result: int) -> str:
    """MAV_MISSION_RESULT value → its enum name (e.g. 'MAV_MISSION_NO_SPACE')."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT({result})"


def command_result_name(result: int) -> str:
    """MAV_RESULT value → its enum name (e.g. 'MAV_RESULT_DENIED')."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT({result})"


def command_name(command: int) -> str:
    """MAV_CMD value → its enum name."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD({command})"


# --- received records -------------------------------------------------------------------


@dataclass(frozen=True)
class MissionRequest:
    """MISSION_REQUEST_INT, or the deprecated MISSION_REQUEST when `legacy`."""

    seq: int
    mission_type: int
    legacy: bool


@dataclass(frozen=True)
class MissionRequestList:
    """MISSION_REQUEST_LIST: a download request."""

    mission_type: int


@dataclass(frozen=True)
class MissionCount:
    """MISSION_COUNT: number of items of a mission about to be transferred."""

    count: int
    mission_type: int


@dataclass(frozen=True)
class MissionAck:
    """MISSION_ACK with its MAV_MISSION_RESULT."""

    result: int
    mission_type: int


@dataclass(frozen=True)
class MissionCurrent:
    """MISSION_CURRENT: the active item seq (never used for timing)."""

    seq: int


@dataclass(frozen=True)
class Heartbeat:
    """HEARTBEAT fields the bridge uses."""

    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass(frozen=True)
class CommandAck:
    """COMMAND_ACK: command id and MAV_RESULT."""

    command: int
    result: int


@dataclass(frozen=True)
class CommandLong:
    """COMMAND_LONG as received (for vehicle-side peers)."""

    command: int
    confirmation: int
    params: tuple[float, ...]


@dataclass(frozen=True)
class GlobalPosition:
    """GLOBAL_POSITION_INT: lat/lon degE7, altitude above home [m], NED velocity [m/s]."""

    time_boot_s: float
    lat_e7: int
    lon_e7: int
    relative_alt_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float


@dataclass(frozen=True)
class SystemTime:
    """SYSTEM_TIME: the vehicle's UTC clock [s since the Unix epoch] and boot time [s]."""

    unix_s: float
    boot_s: float


@dataclass(frozen=True)
class Wind:
    """WIND (ardupilotmega, id 168): the autopilot's wind estimate, the compass direction it
    blows from [deg] and its horizontal speed [m/s]."""

    from_deg: float
    speed_m_s: float


@dataclass(frozen=True)
class ParamValue:
    """PARAM_VALUE: one parameter's name and value."""

    name: str
    value: float


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.rstrip("\x00")


_SIMPLE = {
    "MISSION_REQUEST_INT": lambda m: MissionRequest(m.seq, m.mission_type, False),
    "MISSION_REQUEST": lambda m: MissionRequest(m.seq, m.mission_type, True),
    "MISSION_REQUEST_LIST": lambda m: MissionRequestList(m.mission_type),
    "MISSION_COUNT": lambda m: MissionCount(m.count, m.mission_type),
    "MISSION_ACK": lambda m: MissionAck(m.type, m.mission_type),
    "MISSION_CURRENT": lambda m: MissionCurrent(m.seq),
    "MISSION_ITEM_INT": lambda m: mission_item_from_message(m),
    "HEARTBEAT": lambda m: Heartbeat(m.autopilot, m.base_mode, m.custom_mode, m.system_status),
    "COMMAND_ACK": lambda m: CommandAck(m.command, m.result),
    "COMMAND_LONG": lambda m: CommandLong(m.command, m.confirmation, (
        m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)),
    "GLOBAL_POSITION_INT": lambda m: GlobalPosition(
        m.time_boot_ms / 1e3, m.lat, m.lon, m.relative_alt / 1e3, m.vx / 100, m.vy / 100,
        m.vz / 100),
    "SYSTEM_TIME": lambda m: SystemTime(m.time_unix_usec / 1e6, m.time_boot_ms / 1e3),
    "WIND": lambda m: Wind(m.direction, m.speed),
    "PARAM_VALUE": lambda m: ParamValue(_param_name(m.param_id), m.param_value),
}


def decode(msg):
    """Received pymavlink message → (source system, source component, record), or None."""
    kind = msg.get_type()
    build = _SIMPLE.get(kind)
    if build is None:
        return None
    return msg.get_srcSystem(), msg.get_srcComponent(), build(msg)


# --- messages sent by the ground station -------------------------------------------------


def mission_count_message(count: int, mission_type: int, target_system: int,
                          target_component: int):
    """MISSION_COUNT: starts an upload of `count` items."""
    return mavlink.MAVLink_mission_count_message(target_system, target_component, count,
                                                 mission_type)


def mission_request_list_message(mission_type: int, target_system: int, target_component: int):
    """MISSION_REQUEST_LIST: starts a download."""
    return mavlink.MAVLink_mission_request_list_message(target_system, target_component,
                                                        mission_type)


def mission_request_int_message(seq: int, mission_type: int, target_system: int,
                                target_component: int):
    """MISSION_REQUEST_INT for item `seq` (download)."""
    return mavlink.MAVLink_mission_request_int_message(target_system, target_component, seq,
                                                       mission_type)


def mission_ack_message(result: int, mission_type: int, target_system: int,
                        target_component: int):
    """MISSION_ACK closing a download with a MAV_MISSION_RESULT."""
    return mavlink.MAVLink_mission_ack_message(target_system, target_component, result,
                                               mission_type)


def command_long_message(command: int, params: tuple[float, ...], confirmation: int,
                         target_system: int, target_component: int):
    """COMMAND_LONG with up to seven params (missing ones are 0)."""
    p = tuple(params) + (0.0,) * (7 - len(params))
    return mavlink.MAVLink_command_long_message(target_system, target_component, command,
                                                confirmation, *p)


def command_int_message(command: int, frame: int, params: tuple[float, ...], x: int, y: int,
                        z: float, target_system: int, target_component: int):
    """COMMAND_INT: params 1-4, x/y (degE7 for global frames), z."""
    p = tuple(params) + (0.0,) * (4 - len(params))
    return mavlink.MAVLink_command_int_message(target_system, target_component, frame, command,
                                               0, 0, *p, x, y, z)


def reposition_args(origin, centre_m: tuple[float, float], radius_m: float, ccw: bool,
                    alt_m: float) -> tuple:
    """(command, frame, params, x, y, z) of the GUIDED target as ArduPlane takes it: COMMAND_INT
    MAV_CMD_DO_REPOSITION at the local point `centre_m` [m ENU about `origin`] (degE7, `alt_m`
    above home), param3 the loiter radius [m] (ArduPlane flies it × EAS2TAS²), param4 1
    counter-clockwise / 0 clockwise. (ArduPlane takes only the altitude from
    SET_POSITION_TARGET_GLOBAL_INT.)"""
    lat, lon, _ = enu_to_geodetic(origin, *centre_m)
    return (mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            (-1, 0, radius_m, 1 if ccw else 0), deg_e7(lat), deg_e7(lon), alt_m)


def param_request_read_message(name: str, target_system: int, target_component: int):
    """PARAM_REQUEST_READ of one parameter by name (index -1)."""
    return mavlink.MAVLink_param_request_read_message(target_system, target_component,
                                                      name.encode("ascii"), -1)


def heartbeat_message():
    """The ground station's HEARTBEAT (MAV_TYPE_GCS)."""
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS,
                                             mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                             mavlink.MAV_STATE_ACTIVE, 3)


@dataclass(frozen=True)
class PositionTarget:
    """One guided setpoint as sent: global position (degE7, alt above home [m]), NED velocity
    [m/s], NED yaw [rad] and yaw rate [rad/s]; `type_mask` says which fields are used."""

    time_boot_ms: int
    type_mask: int
    lat_e7: int = 0
    lon_e7: int = 0
    alt_m: float = 0.0
    vn_m_s: float = 0.0
    ve_m_s: float = 0.0
    vd_m_s: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0


#: SET_POSITION_TARGET_GLOBAL_INT mask: position + velocity + yaw used; acceleration and
#: yaw rate ignored (bits 6-8 accel, bit 11 yaw rate).
TYPE_MASK_POSITION = (
    mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
#: SET_POSITION_TARGET_LOCAL_NED mask: velocity + yaw rate only (position, accel, yaw ignored).
TYPE_MASK_VELOCITY = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE)


def position_target_message(target: PositionTarget, target_system: int, target_component: int):
    """PositionTarget → SET_POSITION_TARGET_GLOBAL_INT (position mask) or
    SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED (velocity mask)."""
    if target.type_mask == TYPE_MASK_VELOCITY:
        return mavlink.MAVLink_set_position_target_local_ned_message(
            target.time_boot_ms, target_system, target_component, mavlink.MAV_FRAME_LOCAL_NED,
            target.type_mask, 0.0, 0.0, 0.0, target.vn_m_s, target.ve_m_s, target.vd_m_s,
            0.0, 0.0, 0.0, 0.0, target.yaw_rate_rad_s)
    return mavlink.MAVLink_set_position_target_global_int_message(
        target.time_boot_ms, target_system, target_component,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, target.type_mask, target.lat_e7,
        target.lon_e7, target.alt_m, target.vn_m_s, target.ve_m_s, target.vd_m_s, 0.0, 0.0,
        0.0, target.yaw_rad, target.yaw_rate_rad_s)
