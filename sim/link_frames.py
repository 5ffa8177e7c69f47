"""Fast MAVLink 2 frame encoding for the simulated vehicles' telemetry: unsigned frames packed
with precompiled structs and the X.25 CRC, byte-identical to pymavlink's own (signed frames go
through pymavlink).
"""

from __future__ import annotations

import inspect
import operator
import struct

from salvo.missionitem import mavlink

M = mavlink


class _FastFrames:
    """Unsigned MAVLink 2 frames of the telemetry messages without building a pymavlink
    message object: the payload is packed with the pymavlink class's own `unpacker` (fields in
    its wire order, array fields spread, trailing zeros trimmed), the header is packed in
    `MAVLink_header`'s MAVLink 2 layout (no flags: unsigned) and the checksum comes from
    pymavlink's `x25crc` with the class's CRC_EXTRA — byte for byte what `cls(*args).pack(mav)`
    returns (tests/sim checks that). `encoders` holds one such encoder per class,
    `(args, seq) -> frame`, with the class's layout bound in."""

    #: Stream messages encoded this way.
    CLASSES = (M.MAVLink_heartbeat_message, M.MAVLink_sys_status_message,
               M.MAVLink_global_position_int_message, M.MAVLink_local_position_ned_message,
               M.MAVLink_attitude_message, M.MAVLink_vfr_hud_message,
               M.MAVLink_gps_raw_int_message, M.MAVLink_home_position_message,
               M.MAVLink_extended_sys_state_message, M.MAVLink_system_time_message,
               M.MAVLink_mission_current_message)

    def __init__(self, src_system: int, src_component: int):
        self.encoders = {cls: _frame_encoder(cls, src_system, src_component)
                         for cls in self.CLASSES}

    def frame(self, msg_cls, args: tuple, seq: int) -> bytes:
        """The frame of msg_cls(*args) with sequence number seq."""
        return self.encoders[msg_cls](args, seq)


def _frame_encoder(msg_cls, src_system: int, src_component: int):
    """`(args, seq) -> frame` of msg_cls(*args) from (src_system, src_component) (see
    `_FastFrames`)."""
    params = list(inspect.signature(msg_cls.__init__).parameters.values())[1:]
    defaults = tuple(p.default for p in params if p.default is not inspect.Parameter.empty)
    nparams = len(params)
    wire = [0] * len(msg_cls.orders)
    for i, w in enumerate(msg_cls.orders):
        wire[w] = i
    order = operator.itemgetter(*wire)
    arrays = tuple(msg_cls.array_lengths[i] for i in wire)
    spread = any(arrays)
    pack, header, crc, u16 = msg_cls.unpacker.pack, _HEADER_V2_TAIL.pack, _CRC16, _U16.pack
    extra = bytes([msg_cls.crc_extra])
    id_lo, id_hi = msg_cls.id & 0xFFFF, msg_cls.id >> 16

    def encode(args: tuple, seq: int) -> bytes:
        if len(args) < nparams:
            args += defaults[len(defaults) - (nparams - len(args)):]
        values = order(args)
        if spread:
            values = [x for v, n in zip(values, arrays, strict=True)
                      for x in (v[:n] if n else (v,))]
        payload = pack(*values).rstrip(b"\0") or b"\0"
        # the checksum runs over everything after the magic byte, then CRC_EXTRA
        rest = header(len(payload), 0, 0, seq, src_system, src_component, id_lo,
                      id_hi) + payload
        return b"\xfd" + rest + u16(crc(extra, crc(rest, 0xFFFF)))

    return encode


def _x25crc(data: bytes, start: int) -> int:
    """pymavlink's pure-Python X.25 checksum of data continued from `start` (as its
    fastcrc)."""
    crc = M.x25crc()
    crc.crc = start
    crc.accumulate(data)
    return crc.crc


#: MAVLink's X.25 checksum (data, running crc) as pymavlink computes it: its fastcrc
#: function when present.
_CRC16 = getattr(M, "mcrf4xx", None) or _x25crc
_U16 = struct.Struct("<H")
#: MAVLink 2 header as `MAVLink_header.pack` lays it out, after the magic byte 0xFD: length,
#: incompat and compat flags, seq, system, component, msg id (24 bits).
_HEADER_V2_TAIL = struct.Struct("<BBBBBBHB")


