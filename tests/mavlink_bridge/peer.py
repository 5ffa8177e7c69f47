"""A scripted MAVLink vehicle for the bridge tests: the mission-server side of the mission
protocol plus COMMAND_LONG handling, over a real UDP socket on 127.0.0.1, with scripted faults
(loss both ways, duplicates, reordering, error ACK mid-upload, silence, truncation,
corruption). Written directly against pymavlink, independent of the bridge's own code.

With `signing_key` the vehicle requires MAVLink 2 signing, as an autopilot with a key set does:
it signs what it sends (link id 0) and drops unsigned, wrongly signed and replayed frames
(pymavlink's own check), counting them in `log.rejected` by reason. An upload only replaces
the stored mission once its last item arrived, so an interrupted upload keeps the old one.
"""

from __future__ import annotations

import contextlib
import heapq
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

ITEM_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2",
               "param3", "param4", "x", "y", "z", "mission_type")


@dataclass
class Faults:
    """What the peer does wrong. Probabilities apply per packet, independently."""

    loss: float = 0.0              # drop, both directions
    duplicate: float = 0.0         # deliver twice, both directions
    reorder: float = 0.0           # delay by up to reorder_delay_s, both directions
    reorder_delay_s: float = 0.03
    out_of_order: float = 0.0      # request an earlier seq instead of the next one
    legacy_requests: bool = False  # use the deprecated MISSION_REQUEST
    error_at_seq: int | None = None
    error_result: int = mavlink.MAV_MISSION_NO_SPACE
    silent: bool = False           # never answer anything (heartbeats still sent)
    mute: bool = False             # send nothing at all
    store_only: int | None = None  # accept the whole upload but keep only the first n items
    corrupt_seq: int | None = None  # store this item with param2 changed
    store_as: object = None  # callable(tuple of item values) -> what the vehicle keeps
    rerequest_s: float = 0.1
    seed: int = 1


@dataclass
class PeerLog:
    """What the peer saw, with `time.perf_counter()` stamps."""

    commands: dict = field(default_factory=dict)       # command id → [receipt times]
    setpoints: list = field(default_factory=list)      # (t, msg type, message)
    completed_uploads: int = 0
    rejected: dict = field(default_factory=dict)       # BAD_DATA reason → count


class _Out:
    def __init__(self):
        self.data = b""

    def write(self, b):
        self.data += b


class ScriptedVehicle:
    """A vehicle with system id `sysid` sending to the ground station at 127.0.0.1:gcs_port."""

    def __init__(self, gcs_port: int, *, sysid: int = 1, faults: Faults | None = None,
                 autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                 clock_offset_s: float = 0.0, signing_key: bytes | None = None):
        self.faults = faults or Faults()
        self.sysid = sysid
        self.autopilot = autopilot
        self.clock_offset_s = clock_offset_s
        self.rng = random.Random(self.faults.seed * 1000 + sysid)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.gcs = ("127.0.0.1", gcs_port)
        self.out = _Out()
        self.mav = mavlink.MAVLink(self.out, srcSystem=sysid, srcComponent=1)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        if signing_key is not None:
            stamp = int((time.time() - 1420070400) * 100_000)  # 10 µs units since 2015
            self.mav.signing.secret_key = self.parser.signing.secret_key = bytes(signing_key)
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = self.parser.signing.timestamp = stamp
        self.log = PeerLog()
        self.gcs_ids = (255, 190)  # whoever spoke last
        self.mission: list[tuple] = []
        self.armed = False
        self.custom_mode = 0
        self.position = (-353632610, 1491652300)
        self._rx: list = []
        self._tx: list = []
        self._n = 0
        self._receiving = None  # (count, items list, expected)
        self._last_request = 0.0
        self._rerequests = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name=f"peer {sysid}")
        self._thread.start()

    @property
    def items(self) -> list[tuple]:
        return list(self.mission)

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()

    # --- transport with faults ------------------------------------------------------------

    def _schedule(self, heap, payload, now):
        f = self.faults
        if self.rng.random() < f.loss:
            return
        copies = 2 if self.rng.random() < f.duplicate else 1
        for _ in range(copies):
            delay = self.rng.uniform(0, f.reorder_delay_s) if self.rng.random() < f.reorder else 0
            self._n += 1
            heapq.heappush(heap, (now + delay, self._n, payload))

    def send(self, msg):
        if self.faults.mute:
            return
        self.mav.send(msg)
        data, self.out.data = self.out.data, b""
        self._schedule(self._tx, data, time.perf_counter())

    def _run(self):
        next_beat = 0.0
        while not self._stop.is_set():
            now = time.perf_counter()
            if now >= next_beat:
                next_beat = now + 0.1
                self.send(mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_FIXED_WING, self.autopilot,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0),
                    self.custom_mode, mavlink.MAV_STATE_ACTIVE, 3))
                self.send(mavlink.MAVLink_system_time_message(
                    int((time.time() + self.clock_offset_s) * 1e6), int(now * 1e3) % 2**32))
                self.send(mavlink.MAVLink_global_position_int_message(
                    int(now * 1e3) % 2**32, self.position[0], self.position[1], 0, 30000,
                    900, 0, 0, 0))
            while self._tx and self._tx[0][0] <= now:
                _, _, data = heapq.heappop(self._tx)
                with contextlib.suppress(OSError):  # GCS not bound (yet): UDP loses it
                    self.sock.sendto(data, self.gcs)
            while self._rx and self._rx[0][0] <= now:
                _, _, msg = heapq.heappop(self._rx)
                self._handle(msg, now)
            self._timers(now)
            ready, _, _ = select.select([self.sock], [], [], 0.002)
            if ready:
                try:
                    data = self.sock.recv(4096)
                except OSError:
                    continue
                for msg in self.parser.parse_buffer(data) or []:
                    if msg.get_type() == "BAD_DATA":
                        reason = str(msg.reason)
                        self.log.rejected[reason] = self.log.rejected.get(reason, 0) + 1
                        continue
                    self._schedule(self._rx, msg, now)

    # --- vehicle behaviour ------------------------------------------------------------------

    def _request(self, seq, now):
        self._last_request = now
        cls = (mavlink.MAVLink_mission_request_message if self.faults.legacy_requests
               else mavlink.MAVLink_mission_request_int_message)
        self.send(cls(*self.gcs_ids, seq, 0))

    def _ack(self, result):
        self.send(mavlink.MAVLink_mission_ack_message(*self.gcs_ids, result, 0))

    def _timers(self, now):
        if self._receiving and now - self._last_request > self.faults.rerequest_s:
            self._rerequests += 1
            if self._rerequests > 50:
                self._receiving = None  # give the transfer up, as autopilots do
            else:
                self._request(self._receiving[2], now)

    def _handle(self, msg, now):
        if self.faults.silent:
            return
        self.gcs_ids = (msg.get_srcSystem(), msg.get_srcComponent())
        kind = msg.get_type()
        if kind == "MISSION_COUNT" and msg.mission_type == 0:
            self._rerequests = 0
            if msg.count == 0:
                self.mission = []
                self._ack(mavlink.MAV_MISSION_ACCEPTED)
                return
            self._receiving = [msg.count, [None] * msg.count, 0]
            self._request(0, now)
        elif kind == "MISSION_ITEM_INT":
            self._item(msg, now)
        elif kind == "MISSION_REQUEST_LIST":
            self.send(mavlink.MAVLink_mission_count_message(*self.gcs_ids, len(self.mission), 0))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if 0 <= msg.seq < len(self.mission):
                values = dict(zip(ITEM_FIELDS, self.mission[msg.seq], strict=True))
                self.send(mavlink.MAVLink_mission_item_int_message(*self.gcs_ids, **values))
        elif kind == "COMMAND_LONG":
            self.log.commands.setdefault(msg.command, []).append(now)
            if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = msg.param1 == 1
            elif msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                self.custom_mode = int(msg.param2)
            self.send(mavlink.MAVLink_command_ack_message(msg.command,
                                                          mavlink.MAV_RESULT_ACCEPTED))
        elif kind in ("SET_POSITION_TARGET_GLOBAL_INT", "SET_POSITION_TARGET_LOCAL_NED"):
            self.log.setpoints.append((now, kind, msg))

    def _item(self, msg, now):
        r = self._receiving
        if r is None:
            if self.mission and msg.seq == len(self.mission) - 1:
                self._ack(mavlink.MAV_MISSION_ACCEPTED)  # final ACK was lost: repeat it
            return
        count, items, expected = r
        if msg.seq == self.faults.error_at_seq:
            self._receiving = None
            self._ack(self.faults.error_result)
            return
        if msg.seq != expected:
            self._request(expected, now)
            return
        values = tuple(getattr(msg, f) for f in ITEM_FIELDS)
        if msg.seq == self.faults.corrupt_seq:
            values = values[:6] + (values[6] + 1.0,) + values[7:]
        items[expected] = values
        r[2] = expected = expected + 1
        self._rerequests = 0
        if expected == count:
            keep = self.faults.store_only
            self.mission = items if keep is None else items[:keep]
            if self.faults.store_as is not None:
                self.mission = [self.faults.store_as(v) for v in self.mission]
            self._receiving = None
            self.log.completed_uploads += 1
            self._ack(mavlink.MAV_MISSION_ACCEPTED)
        elif self.rng.random() < self.faults.out_of_order:
            self._request(self.rng.randrange(expected), now)
        else:
            self._request(expected, now)
