"""Link stage: one vehicle's MAVLink 2 endpoint over UDP — the only place the simulator builds
or parses MAVLink messages.

Identity: system id = vehicle sysid, component id 1, MAV_TYPE_FIXED_WING,
MAV_AUTOPILOT_ARDUPILOTMEGA, ArduPlane custom modes. By default the vehicle sends to
127.0.0.1:port (like SITL's GCS output; connect with `udpin:0.0.0.0:port` or MAVSDK
`udpin://0.0.0.0:port`) and answers on that socket; with `listen` it binds 0.0.0.0:port and
talks to every peer that has sent it a valid packet (`udpout:127.0.0.1:port`).

Inbound: messages for another system or component are ignored (target 0 = broadcast is
accepted); bad CRC, unknown ids, truncated frames and out-of-range values are counted in
`stats` and ignored. Commands (COMMAND_LONG and COMMAND_INT) always get a COMMAND_ACK.
Mission protocol server for mission, fence and rally types: upload (MISSION_COUNT, partial
MISSION_WRITE_PARTIAL_LIST), download (no final ACK awaited), MISSION_CLEAR_ALL; an upload is
committed only when complete and valid, so an interrupted one keeps the old mission. Items
are re-requested after 1.5 s (wall) and the transfer is cancelled after 5 retries. PARAM
protocol over the autopilot's table; MAVLink-FTP is refused with a NAK so MAVProxy falls back
to PARAM_REQUEST_LIST. Streams follow sim time and can be changed with SET_MESSAGE_INTERVAL,
REQUEST_DATA_STREAM or answered once with REQUEST_MESSAGE.

The link is put together from modules by job: `sim.link_frames` (fast unsigned frames),
`sim.link_telemetry` (message builders and streams), `sim.link_mission` (mission protocol);
`VehicleLink` (this module) holds the transport, dispatch, commands, parameters and GUIDED
setpoints.

tlog: every packet in or out, prefixed by its big-endian sim-UTC microsecond stamp, as read by
pymavlink's `mavlogdump.py`.
"""

from __future__ import annotations

import math
import socket
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from salvo.geodesy import geodetic_to_enu
from salvo.missionitem import mavlink
from salvo.signing import KEY_BYTES, SigningStats, install_checker, signing_timestamp
from sim.ap_params import _GUIDED
from sim.autopilot import (
    R_ACCEPTED,
    R_DENIED,
    GuidedTarget,
)
from sim.link_frames import _FastFrames
from sim.link_mission import MISSION_RETRIES, MISSION_TIMEOUT_S, MissionProtocol, _Upload
from sim.link_telemetry import SENSORS, TelemetryStreams, _Projector

if TYPE_CHECKING:
    from sim.simvehicle import SimVehicle

M = mavlink
#: Largest datagram the link sends [bytes].
MAX_DATAGRAM = 1400
FTP_OP_NAK = 129
FTP_OPEN_FILE_RO = 4
FTP_ERR_FILE_NOT_FOUND = 10
FTP_ERR_UNKNOWN_COMMAND = 7
FORCE_ARM_MAGIC = 21196

#: Default stream intervals [s, sim time].
DEFAULT_STREAMS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.1,
    M.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    M.MAVLINK_MSG_ID_VFR_HUD: 0.2,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 0.2,
    M.MAVLINK_MSG_ID_HOME_POSITION: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_WIND: 1.0,
}
#: REQUEST_DATA_STREAM groups (ArduPilot's grouping) → message ids.
DATA_STREAM_GROUPS = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (M.MAVLINK_MSG_ID_GPS_RAW_INT,),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS,
                                        M.MAVLINK_MSG_ID_MISSION_CURRENT,
                                        M.MAVLINK_MSG_ID_GPS_RAW_INT),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                 M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME,
                               M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_WIND),
}
DATA_STREAM_GROUPS[M.MAV_DATA_STREAM_ALL] = tuple(
    {i for ids in DATA_STREAM_GROUPS.values() for i in ids})
GLOBAL_INT_FRAMES = {M.MAV_FRAME_GLOBAL_INT: False, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: True,
                     M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: True}
#: Accepted unsigned while signing is required (ArduPilot's rule: the radio's own reports).
UNSIGNED_ALLOWED = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS})



@dataclass
class LinkStats:
    """Inbound traffic counters: accepted packets and each kind that was ignored."""

    #: Datagrams read (every one, good or bad).
    datagrams: int = 0
    received: int = 0
    bad_crc: int = 0
    malformed: int = 0
    unknown_id: int = 0
    truncated: int = 0
    foreign_target: int = 0
    rejected_value: int = 0
    send_errors: int = 0
    #: Signing required (`signing_key`): frames dropped unsigned, with a wrong signature,
    #: replayed (timestamp not newer than the stream's last) or a new stream over a minute old.
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    old_stream: int = 0

    @property
    def ignored(self) -> int:
        """Everything counted and dropped."""
        return (self.bad_crc + self.malformed + self.unknown_id + self.truncated
                + self.foreign_target + self.rejected_value + self.signature_rejected)

    @property
    def signature_rejected(self) -> int:
        """Frames dropped by the signature check."""
        return self.unsigned + self.bad_signature + self.replayed + self.old_stream


#: Names tests and other modules read from here (the facade of the link modules).
__all__ = ["DEFAULT_STREAMS", "MISSION_RETRIES", "MISSION_TIMEOUT_S", "SENSORS", "LinkStats",
           "VehicleLink", "_FastFrames"]


class VehicleLink(TelemetryStreams, MissionProtocol):
    """MAVLink endpoint of one `SimVehicle` (see module docstring)."""

    def __init__(self, vehicle: SimVehicle, *, port: int, listen: bool,
                 tlog_path: str | Path | None, epoch_utc_s: float,
                 signing_key: bytes | None = None, batch: bool = False):
        self.vehicle = vehicle
        self.ap = vehicle.autopilot
        self.sysid = vehicle.sysid
        self.port = port
        self.listen = listen
        self.epoch_utc_s = epoch_utc_s
        self.origin = vehicle.scenario.origin
        self.stats = LinkStats()
        self.tx = M.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        self.rx = M.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        self.rx.robust_parsing = True
        self._fast = _FastFrames(self.sysid, 1)
        #: With `batch`, `tick` leaves the frames queued for the world's next `flush()` (or a
        #: full datagram): fewer, fuller datagrams while running accelerated.
        self.batch = batch
        self.signing_key = None
        self._sig_stats = SigningStats()
        if signing_key is not None:
            self._setup_signing(signing_key)
        #: the fast encoders by class while unsigned (signed frames go through pymavlink)
        self._encoders = self._fast.encoders if self.signing_key is None else {}
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if listen:
            self.sock.bind(("0.0.0.0", port))
            self.peers: dict[tuple[str, int], None] = {}
            self.pymavlink_url = f"udpout:127.0.0.1:{port}"
            self.mavsdk_url = f"udpout://127.0.0.1:{port}"
        else:
            self.sock.bind(("127.0.0.1", 0))
            self.peers = {("127.0.0.1", port): None}
            self.pymavlink_url = f"udpin:0.0.0.0:{port}"
            self.mavsdk_url = f"udpin://0.0.0.0:{port}"
        self.sock.setblocking(False)
        self._tlog = open(tlog_path, "wb") if tlog_path is not None else None  # noqa: SIM115
        self.intervals = dict(DEFAULT_STREAMS)
        self._due = dict.fromkeys(self.intervals, 0.0)
        self._next_due = 0.0
        self._upload: _Upload | None = None
        self._after_ack: list = []
        self._out = bytearray()
        self.sent = 0
        self._snap_t = -1.0
        self._snap: tuple = ()
        self._projector = _Projector(self.origin)
        #: GPS_RAW_INT eph/epv [cm]: twice the configured 1-σ noise.
        self._eph = min(int(100 * max(vehicle.options.gps_noise_m, 0.01) * 2), 65534)
        self._home_key: tuple | None = None
        self._home_geo: tuple = ()
        self._t = 0.0
        self._builders = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self._mission_current,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            M.MAVLINK_MSG_ID_FENCE_STATUS: self._fence_status,
            M.MAVLINK_MSG_ID_WIND: self._wind,
        }
        self._handlers = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "MISSION_COUNT": self._on_mission_count,
            "MISSION_WRITE_PARTIAL_LIST": self._on_partial_list,
            "MISSION_ITEM_INT": self._on_mission_item,
            "MISSION_ITEM": self._on_mission_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_mission_request,
            "MISSION_REQUEST": self._on_mission_request,
            "MISSION_CLEAR_ALL": self._on_clear_all,
            "MISSION_ACK": self._on_mission_ack,
            "MISSION_SET_CURRENT": self._on_set_current,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_target_global,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_target_local,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
            "TIMESYNC": self._on_timesync,
        }

    # ----------------------------------------------------------------- transport
    def sockets(self) -> list[socket.socket]:
        """Sockets the world's select() waits on."""
        return [self.sock]

    def close(self) -> None:
        """Close the socket and the tlog."""
        self.sock.close()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def _stamp(self) -> bytes:
        return struct.pack(">Q", int(round((self.epoch_utc_s + self._t) * 1e6)))

    def _setup_signing(self, key: bytes) -> None:
        """Require signed frames (see `LinkStats`) and sign everything sent, as pymavlink's
        `mavfile.setup_signing` sets a link up; one signing state for both directions, so the
        outgoing timestamp never falls behind the newest verified incoming one."""
        if not isinstance(key, bytes | bytearray) or len(key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes")
        self.signing_key = bytes(key)
        sg = self.tx.signing
        sg.secret_key = self.signing_key
        sg.sign_outgoing = True
        sg.link_id = 0
        sg.timestamp = signing_timestamp()
        sg.allow_unsigned_callback = _allow_unsigned
        self.rx.signing = sg
        install_checker(self.rx, self._sig_stats)

    def _send(self, msg) -> None:
        """Queue one message; `flush()` sends the queue as one datagram per peer."""
        tx = self.tx
        self._queue(msg.pack(tx))

    def _emit(self, msg_cls, args: tuple) -> None:
        """Queue msg_cls(*args): the fast encoder when unsigned, pymavlink's pack when signed."""
        encode = self._encoders.get(msg_cls)
        self._queue(encode(args, self.tx.seq) if encode is not None
                    else msg_cls(*args).pack(self.tx))

    def _queue(self, buf: bytes) -> None:
        tx = self.tx
        tx.seq = (tx.seq + 1) & 0xFF
        self.sent += 1
        out = self._out
        if len(out) + len(buf) > MAX_DATAGRAM:
            self.flush()
        out += buf
        if self._tlog is not None:
            self._tlog.write(self._stamp() + buf)

    def flush(self) -> None:
        """Send the queued frames (several MAVLink frames per datagram, as ArduPilot does)."""
        if not self._out:
            return
        data = bytes(self._out)
        self._out.clear()
        for peer in self.peers:
            try:
                self.sock.sendto(data, peer)
            except OSError:
                self.stats.send_errors += 1

    def poll(self) -> None:
        """Read and handle every waiting datagram."""
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from an absent ground station
                self.stats.send_errors += 1
                continue
            self.handle_datagram(data, addr)
            self.flush()

    def handle_datagram(self, data: bytes, addr: tuple[str, int] | None = None) -> None:
        """Parse one datagram independently of any other and handle its messages."""
        self.stats.datagrams += 1
        try:
            msgs = self.rx.parse_buffer(data) or []
        except (M.MAVError, struct.error, ValueError, IndexError):
            msgs = []
            self.stats.malformed += 1
        if self.rx.buf_len() > 0:
            self.stats.truncated += 1
        self.rx.buf = bytearray()
        self.rx.buf_index = 0
        self.rx.expected_length = M.HEADER_LEN_V1 + 2
        if self._tlog is not None and msgs:
            self._tlog.write(self._stamp() + bytes(data))
        for msg in msgs:
            self._dispatch(msg, addr)

    def _dispatch(self, msg, addr) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if "signature" in msg.reason and self.signing_key is not None:
                self._count_signature(msg.data)
            elif "CRC" in msg.reason:
                self.stats.bad_crc += 1
            else:
                self.stats.malformed += 1
            return
        if kind.startswith("UNKNOWN_"):
            self.stats.unknown_id += 1
            return
        tsys = getattr(msg, "target_system", 0)
        tcomp = getattr(msg, "target_component", 0)
        if tsys not in (0, self.sysid) or tcomp not in (0, 1):
            self.stats.foreign_target += 1
            return
        self.stats.received += 1
        if self.listen and addr is not None:
            self.peers[addr] = None
        handler = self._handlers.get(kind)
        if handler is not None:
            handler(msg)

    def _count_signature(self, frame) -> None:
        """A frame the signature check refused: unsigned, or signed and failed (the checker
        counted how)."""
        st, sg = self.stats, self._sig_stats
        if len(frame) > 2 and frame[2] & M.MAVLINK_IFLAG_SIGNED:
            st.bad_signature, st.replayed = sg.bad_signature, sg.replayed
            st.old_stream = sg.old_stream
        else:
            st.unsigned += 1

    def _reject(self, text: str) -> None:
        self.stats.rejected_value += 1
        self._statustext(M.MAV_SEVERITY_WARNING, text)

    # ----------------------------------------------------------------- commands
    def _ack(self, msg, command: int, result: int, text: str | None = None) -> None:
        self._send(M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                 msg.get_srcComponent()))
        for reply in self._after_ack:
            self._send(reply)
        self._after_ack.clear()
        if text:
            self._statustext(M.MAV_SEVERITY_WARNING if result != R_ACCEPTED
                             else M.MAV_SEVERITY_INFO, text)

    def _on_command_long(self, msg) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)
        self._command(msg, msg.command, params)

    def _on_command_int(self, msg) -> None:
        if msg.command == M.MAV_CMD_DO_REPOSITION:
            self._ack(msg, msg.command, *self._reposition(msg))
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                  msg.z)
        self._command(msg, msg.command, params)

    def _reposition(self, msg) -> tuple[int, str | None]:
        """COMMAND_INT MAV_CMD_DO_REPOSITION: x/y degE7, z altitude in the frame, param2 bit 0
        change mode, param3 loiter radius [m], param4 ≠ 0 counter-clockwise."""
        relative = GLOBAL_INT_FRAMES.get(msg.frame)
        if relative is None:
            return R_DENIED, f"DO_REPOSITION frame {msg.frame} unsupported"
        if not (abs(msg.x) <= 900_000_000 and abs(msg.y) <= 1_800_000_000) \
                or not all(math.isfinite(v) for v in (msg.param2, msg.param3, msg.param4)):
            return R_DENIED, f"DO_REPOSITION {msg.x}, {msg.y} degE7 or params invalid"
        e, n, _ = geodetic_to_enu(self.origin, msg.x * 1e-7, msg.y * 1e-7)
        alt = msg.z if relative else msg.z - self.origin.alt_m
        return self.ap.reposition(float(e), float(n), float(alt) if math.isfinite(alt)
                                  else math.nan, radius_m=float(msg.param3),
                                  ccw=msg.param4 != 0,
                                  change_mode=bool(int(msg.param2) & 1))

    def _command(self, msg, command: int, p: tuple) -> None:
        ap = self.ap
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                self._reject(f"ARM_DISARM param1 {p[0]} not 0 or 1")
                result, text = R_DENIED, None
            else:
                result, text = ap.arm(p[0] == 1.0, force=p[1] == FORCE_ARM_MAGIC)
        elif command == M.MAV_CMD_DO_SET_MODE:
            result, text = self._set_mode(p[0], p[1])
        elif command == M.MAV_CMD_MISSION_START:
            result, text = ap.mission_start(p[0], p[1])
        elif command == M.MAV_CMD_DO_CHANGE_SPEED:
            result, text = ap.change_speed(p[0], p[1])
        elif command == M.MAV_CMD_GUIDED_CHANGE_SPEED:
            result, text = ap.guided_change_speed(p[0], p[1])
        elif command == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            result, text = ap.set_current(p[0])
        elif command == M.MAV_CMD_REQUEST_MESSAGE:
            result, text = self._request_message(p[0])
        elif command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result, text = self._message_interval(p[0], p[1])
        elif command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result, text = self._request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        elif command == M.MAV_CMD_GET_HOME_POSITION:
            result, text = self._request_message(M.MAVLINK_MSG_ID_HOME_POSITION)
        elif command == M.MAV_CMD_DO_FENCE_ENABLE:
            result, text = ap.fence_enable(p[0])
        else:
            result, text = M.MAV_RESULT_UNSUPPORTED, None
        if result == R_DENIED and text:
            self.stats.rejected_value += 1
        self._ack(msg, command, result, text)

    def _set_mode(self, base_mode: float, custom_mode: float) -> tuple[int, str | None]:
        if not (math.isfinite(base_mode) and math.isfinite(custom_mode)):
            return R_DENIED, f"set mode {base_mode}/{custom_mode} is not a number"
        if not int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return R_DENIED, f"base_mode {int(base_mode)} lacks CUSTOM_MODE_ENABLED (1)"
        return self.ap.set_mode(int(custom_mode))

    def _on_set_mode(self, msg) -> None:
        result, text = self._set_mode(float(msg.base_mode), float(msg.custom_mode))
        self._ack(msg, M.MAV_CMD_DO_SET_MODE, result, text)

    def _request_message(self, mid: float) -> tuple[int, str | None]:
        builder = self._builders.get(int(mid)) if math.isfinite(mid) else None
        if builder is None:
            return R_DENIED, f"REQUEST_MESSAGE id {mid} not provided"
        cls, args = builder()
        self._after_ack.append(cls(*args))
        return R_ACCEPTED, None

    def _message_interval(self, mid: float, interval_us: float) -> tuple[int, str | None]:
        if not math.isfinite(mid) or int(mid) not in self._builders \
                or int(mid) == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return R_DENIED, f"SET_MESSAGE_INTERVAL: message id {mid} cannot be streamed"
        if not math.isfinite(interval_us) or interval_us < -1:
            return R_DENIED, f"SET_MESSAGE_INTERVAL interval {interval_us} us below -1"
        mid = int(mid)
        if interval_us == -1:
            self._set_interval(mid, None)
        elif interval_us == 0:
            self._set_interval(mid, DEFAULT_STREAMS.get(mid))
        else:
            self._set_interval(mid, max(interval_us * 1e-6, 0.02))
        return R_ACCEPTED, None

    def _on_request_data_stream(self, msg) -> None:
        ids = DATA_STREAM_GROUPS.get(msg.req_stream_id)
        if ids is None:
            return
        rate = msg.req_message_rate
        for mid in ids:
            if msg.start_stop == 0 or rate == 0:
                self._set_interval(mid, None)
            else:
                self._set_interval(mid, 1.0 / min(rate, 50))

    # ----------------------------------------------------------------- parameters
    def _param_value(self, index: int):
        p = self.ap.params
        name = p.names[index]
        kind = M.MAV_PARAM_TYPE_INT16 if p.specs[name].integer else M.MAV_PARAM_TYPE_REAL32
        return M.MAVLink_param_value_message(name.encode(), float(p[name]), kind,
                                             len(p.names), index)

    def _on_param_list(self, msg) -> None:
        for i in range(len(self.ap.params.names)):
            self._send(self._param_value(i))

    def _on_param_read(self, msg) -> None:
        names = self.ap.params.names
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                self._reject(f"PARAM_REQUEST_READ index {msg.param_index} >= {len(names)}")
                return
            self._send(self._param_value(msg.param_index))
        elif name in names:
            self._send(self._param_value(names.index(name)))
        else:
            self._reject(f"no parameter {name!r}")

    def _on_param_set(self, msg) -> None:
        names = self.ap.params.names
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
        if name not in names:
            self._reject(f"PARAM_SET: no parameter {name!r}")
            return
        err = self.ap.params.set(name, float(msg.param_value))
        self._send(self._param_value(names.index(name)))
        if err is not None:
            self._reject(err)

    # ----------------------------------------------------------------- GUIDED setpoints
    def _on_target_global(self, msg) -> None:
        relative = GLOBAL_INT_FRAMES.get(msg.coordinate_frame)
        if relative is None:
            self._reject(f"position target frame {msg.coordinate_frame} unsupported")
            return
        mask = msg.type_mask
        x = y = alt = math.nan
        if not mask & 0b11:
            if not (abs(msg.lat_int) <= 900_000_000 and abs(msg.lon_int) <= 1_800_000_000):
                self._reject(f"position target {msg.lat_int}, {msg.lon_int} degE7 out of range")
                return
            e, n, _ = geodetic_to_enu(self.origin, msg.lat_int * 1e-7, msg.lon_int * 1e-7)
            x, y = float(e), float(n)
        if not mask & 0b100:
            alt = msg.alt if relative else msg.alt - self.origin.alt_m
        if self.ap.arduplane:  # GCS_MAVLINK_Plane: only the altitude, only in GUIDED
            if self.ap.mode == _GUIDED and not math.isnan(alt):
                self.ap.alt_cmd = alt
            return
        self._set_target(msg, x, y, alt)

    def _on_target_local(self, msg) -> None:
        frame = msg.coordinate_frame
        if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED):
            self._reject(f"position target frame {frame} unsupported (1 or 7)")
            return
        mask = msg.type_mask
        x = y = alt = math.nan
        if not mask & 0b11:
            x, y = msg.y, msg.x
            if frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
                nav = self.vehicle.nav()
                x, y = x + nav.x, y + nav.y
        if not mask & 0b100:
            alt = -msg.z
        self._set_target(msg, x, y, alt)

    def _set_target(self, msg, x: float, y: float, alt: float) -> None:
        mask = msg.type_mask
        for f in _used_fields(msg, mask):
            value = getattr(msg, f)
            if not math.isfinite(value) or abs(value) > 1e7:
                self._reject(f"position target {f} = {value} (finite, |value| <= 1e7)")
                return
        vx = vy = math.nan
        if not mask & 0b11000:
            vx, vy = msg.vy, msg.vx
        if math.isnan(x) and math.isnan(vx):
            self._reject(f"position target type_mask {mask:#x} ignores position and velocity")
            return
        # yaw rate: NED (clockwise) → math convention; time_boot_ms: the sender's stamp
        yaw_rate = math.nan
        if not mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE and math.isfinite(
                msg.yaw_rate) and abs(msg.yaw_rate) <= 100.0:
            yaw_rate = -float(msg.yaw_rate)
        err = self.ap.set_guided_target(GuidedTarget(x=x, y=y, alt=alt, vx=vx, vy=vy,
                                                     t_sim=self._t, t_wall=time.monotonic(),
                                                     yaw_rate=yaw_rate,
                                                     t_stamp=msg.time_boot_ms * 1e-3))
        if err is not None:
            self._reject(err)
        elif not math.isnan(alt):
            self.ap.alt_cmd = alt

    # ----------------------------------------------------------------- misc
    def _on_ftp(self, msg) -> None:
        payload = bytes(msg.payload)
        seq = payload[0] | (payload[1] << 8)
        session, opcode = payload[2], payload[3]
        err = FTP_ERR_FILE_NOT_FOUND if opcode == FTP_OPEN_FILE_RO else FTP_ERR_UNKNOWN_COMMAND
        reply = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, FTP_OP_NAK, 1, opcode,
                            0, 0, 0) + bytes([err])
        reply = reply + bytes(251 - len(reply))
        self._send(M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(),
                                                            msg.get_srcComponent(),
                                                            list(reply)))

    def _on_timesync(self, msg) -> None:
        if msg.tc1 == 0:
            self._send(M.MAVLink_timesync_message(int(self._t * 1e9), msg.ts1))


def _used_fields(msg, mask: int) -> list[str]:
    """Float fields of a setpoint that its type_mask does not ignore."""
    names = []
    if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
        if not mask & 0b11:
            names += ["x", "y"]
        if not mask & 0b100:
            names.append("z")
    elif not mask & 0b100:
        names.append("alt")
    if not mask & 0b11000:
        names += ["vx", "vy"]
    return names


def _allow_unsigned(_mav, msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback while signing is required."""
    return msg_id in UNSIGNED_ALLOWED


