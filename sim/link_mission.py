"""Mission protocol server of a simulated vehicle's link, for mission, fence and rally types:
upload (MISSION_COUNT, partial MISSION_WRITE_PARTIAL_LIST), download (no final ACK awaited),
MISSION_CLEAR_ALL, MISSION_SET_CURRENT. An upload is committed only when complete and valid, so
an interrupted one keeps the old mission; items are re-requested after MISSION_TIMEOUT_S [s,
wall clock] and the transfer is cancelled after MISSION_RETRIES.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from salvo.geodesy import deg_e7
from salvo.missionitem import MissionItem, mavlink, mission_item_from_message
from sim.autopilot import (
    MAX_MISSION_ITEMS,
    R_ACCEPTED,
    validate_item,
)

M = mavlink
#: Mission protocol: item timeout [s, wall] and retries before an upload is cancelled.
MISSION_TIMEOUT_S = 1.5
MISSION_RETRIES = 5
FLOAT_ITEM_GLOBAL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                      M.MAV_FRAME_GLOBAL_TERRAIN_ALT})


@dataclass
class _Upload:
    """A mission upload in progress (full or partial); items are staged, not live."""

    mission_type: int
    items: list
    start: int
    end: int
    peer: tuple[int, int]
    expected: int
    last_wall: float
    retries: int = 0




class MissionProtocol:
    """Mission transfers (a mixin of `sim.link.VehicleLink`)."""

    # ----------------------------------------------------------------- mission protocol
    def _mission_ack(self, peer: tuple[int, int], mission_type: int, result: int) -> None:
        self._send(M.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type))

    def _request_item(self) -> None:
        up = self._upload
        self._send(M.MAVLink_mission_request_int_message(up.peer[0], up.peer[1], up.expected,
                                                         up.mission_type))
        up.last_wall = time.monotonic()

    def _on_mission_count(self, msg) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", 0)
        self._upload = None
        if mtype not in (0, 1, 2):
            self._reject(f"MISSION_COUNT mission_type {mtype} not 0..2")
            self._mission_ack(peer, mtype, M.MAV_MISSION_UNSUPPORTED)
            return
        if msg.count > MAX_MISSION_ITEMS:
            self._reject(f"MISSION_COUNT {msg.count} above {MAX_MISSION_ITEMS} items")
            self._mission_ack(peer, mtype, M.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:
            self.ap.commit_mission(mtype, ())
            self._mission_ack(peer, mtype, M.MAV_MISSION_ACCEPTED)
            return
        self._upload = _Upload(mtype, [None] * msg.count, 0, msg.count - 1, peer, 0, 0.0)
        self._request_item()

    def _on_partial_list(self, msg) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", 0)
        stored = list(self.ap.stored(mtype))
        n = len(stored)
        start = msg.start_index
        end = n - 1 if msg.end_index == -1 else msg.end_index
        if not (0 <= start < n and start <= end < n):
            self._reject(f"partial write {msg.start_index}..{msg.end_index} outside 0..{n - 1}")
            self._mission_ack(peer, mtype, M.MAV_MISSION_ERROR)
            return
        self._upload = _Upload(mtype, stored, start, end, peer, start, 0.0)
        self._request_item()

    def _on_mission_item(self, msg) -> None:
        up = self._upload
        if up is None or getattr(msg, "mission_type", 0) != up.mission_type:
            return
        if msg.seq != up.expected:
            self._request_item()
            return
        item = self._item_from(msg)
        if item is None:
            return
        result, reason = validate_item(item)
        if result != M.MAV_MISSION_ACCEPTED:
            self._upload = None
            self._reject(reason)
            self._mission_ack(up.peer, up.mission_type, result)
            return
        up.items[msg.seq] = item
        up.expected += 1
        up.retries = 0
        if up.expected <= up.end:
            self._request_item()
            return
        self._upload = None
        self._mission_ack(up.peer, up.mission_type,
                          self.ap.commit_mission(up.mission_type, tuple(up.items)))

    def _item_from(self, msg) -> MissionItem | None:
        """MISSION_ITEM_INT or MISSION_ITEM → MissionItem; None (counted) if out of range."""
        if msg.get_type() == "MISSION_ITEM_INT":
            return mission_item_from_message(msg)
        x, y = msg.x, msg.y
        if msg.frame in FLOAT_ITEM_GLOBAL_FRAMES:
            if not (math.isfinite(x) and math.isfinite(y) and abs(x) <= 90 and abs(y) <= 180):
                self._upload = None
                self._reject(f"MISSION_ITEM {msg.seq}: position {x}, {y} out of range")
                self._mission_ack((msg.get_srcSystem(), msg.get_srcComponent()),
                                  getattr(msg, "mission_type", 0), M.MAV_MISSION_INVALID_PARAM5_X)
                return None
            x, y = deg_e7(x), deg_e7(y)
        else:
            x = int(x) if math.isfinite(x) else 0
            y = int(y) if math.isfinite(y) else 0
        return MissionItem(seq=msg.seq, frame=msg.frame, command=msg.command,
                           current=msg.current, autocontinue=msg.autocontinue,
                           param1=msg.param1, param2=msg.param2, param3=msg.param3,
                           param4=msg.param4, x=x, y=y, z=msg.z,
                           mission_type=getattr(msg, "mission_type", 0))

    def _upload_timeout(self) -> None:
        up = self._upload
        if time.monotonic() - up.last_wall < MISSION_TIMEOUT_S:
            return
        if up.retries >= MISSION_RETRIES:
            self._upload = None
            self._statustext(M.MAV_SEVERITY_WARNING, "mission upload timed out; old mission kept")
            self._mission_ack(up.peer, up.mission_type, M.MAV_MISSION_OPERATION_CANCELLED)
            return
        up.retries += 1
        self._request_item()

    def _on_request_list(self, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        self._send(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                   len(self.ap.stored(mtype)), mtype))

    def _on_mission_request(self, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        items = self.ap.stored(mtype)
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if not 0 <= msg.seq < len(items):
            self._reject(f"mission request {msg.seq} outside 0..{len(items) - 1}")
            self._mission_ack(peer, mtype, M.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = items[msg.seq]
        cur = 1 if msg.seq == self.ap.current and mtype == 0 else 0
        if msg.get_type() == "MISSION_REQUEST_INT":
            out = M.MAVLink_mission_item_int_message(
                peer[0], peer[1], it.seq, it.frame, it.command, cur, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype)
        else:
            glob = it.frame in FLOAT_ITEM_GLOBAL_FRAMES
            x, y = (it.x * 1e-7, it.y * 1e-7) if glob else (float(it.x), float(it.y))
            out = M.MAVLink_mission_item_message(
                peer[0], peer[1], it.seq, it.frame, it.command, cur, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, x, y, it.z, mtype)
        self._send(out)

    def _on_clear_all(self, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        types = (0, 1, 2) if mtype == M.MAV_MISSION_TYPE_ALL else (mtype,)
        self._upload = None
        for t in types:
            self.ap.commit_mission(t, ())
        self._mission_ack((msg.get_srcSystem(), msg.get_srcComponent()), mtype,
                          M.MAV_MISSION_ACCEPTED)

    def _on_mission_ack(self, msg) -> None:
        up = self._upload
        if up is not None and msg.type != M.MAV_MISSION_ACCEPTED:
            self._upload = None  # the ground station gave up: keep the old mission

    def _on_set_current(self, msg) -> None:
        result, text = self.ap.set_current(float(msg.seq))
        if result != R_ACCEPTED:
            self._reject(text)
        self._emit(*self._mission_current())

