"""Protocol stage: the MAVLink mission and command protocols, ground-station side.

Upload: MISSION_COUNT → (MISSION_REQUEST_INT | legacy MISSION_REQUEST) → MISSION_ITEM_INT …
→ MISSION_ACK, with mission_type set. Every request is answered at once with the requested
item (re-requests, duplicates and out-of-order requests included; a legacy MISSION_REQUEST is
answered with MISSION_ITEM_INT too, so no coordinate precision is lost). Waiting for the first
request times out after 1500 ms, for the next request or the final ACK after 250 ms; on a
timeout the last message is sent again, at most 5 times in a row without progress. Any error
MISSION_ACK is terminal and reported by its MAV_MISSION_RESULT name. If the final ACK is lost
and the resent last item draws an error ACK (some autopilots answer a stray item that way),
the outcome is left to the read-back, which is always done by `upload_verified`.

Download: MISSION_REQUEST_LIST → MISSION_COUNT → MISSION_REQUEST_INT per seq → MISSION_ITEM_INT
→ our MISSION_ACK, same timeouts and retries. `upload_verified` uploads, downloads and compares
item by item; a mismatch is an error. A transfer that timed out is started over (`attempts`);
error ACKs are not retried. A restarted download keeps the items already read (when the
vehicle reports the same count) and goes on from the first missing one; a restart that read
at least one new item does not use up an attempt. (Under 30 % loss each way one exchange in
two fails, so some item of a 152-item read-back almost surely exhausts its 5 retries; starting
over from item 0 then made long read-backs all but impossible.)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

from mavlink_bridge import wire
from mavlink_bridge.link import Channel
from mavlink_bridge.wire import MissionItem, mavlink
from salvo.ardupilot_mission import STORAGE_MODELS, UnstorableItem, identity
from salvo.errors import SalvoError

TIMEOUT_S = 1.5
ITEM_TIMEOUT_S = 0.25
RETRIES = 5
TIMEOUT = "timeout"


class MissionUploadError(SalvoError):
    """A mission transfer failed: names the aircraft, the item seq and the MAV_MISSION_RESULT
    name (or 'timeout' / 'mismatch')."""

    def __init__(self, aircraft_id: str, result: str, seq: int | None, detail: str):
        self.aircraft_id = aircraft_id
        self.result = result
        self.seq = seq
        where = "mission" if seq is None else f"item {seq}"
        super().__init__(f"{aircraft_id}: {where}: {result}: {detail}")


class CommandError(SalvoError):
    """A COMMAND_LONG was refused or never acknowledged."""

    def __init__(self, aircraft_id: str, command: int, result: str):
        self.aircraft_id = aircraft_id
        self.result = result
        super().__init__(f"{aircraft_id}: {wire.command_name(command)}: {result}")


@dataclass(frozen=True)
class TransferStats:
    """One transfer: wall time [s], messages resent after timeouts, requests answered."""

    duration_s: float
    resends: int
    requests: int
    ack_uncertain: str | None = None


@dataclass(frozen=True)
class UploadResult:
    """A verified upload: the items read back equal the items sent; `attempts` counts the
    transfers started (upload + download, restarts included)."""

    aircraft_id: str
    n_items: int
    attempts: int
    upload: TransferStats
    download: TransferStats

    @property
    def duration_s(self) -> float:
        return self.upload.duration_s + self.download.duration_s


class _Waiter:
    """Deadline + retry budget for one transfer step."""

    def __init__(self, retries: int):
        self.retries = retries
        self.left = retries
        self.resends = 0
        self.deadline = 0.0

    def arm(self, timeout_s: float) -> None:
        self.deadline = time.monotonic() + timeout_s

    def remaining(self) -> float:
        return self.deadline - time.monotonic()

    def progress(self) -> None:
        self.left = self.retries

    def retry(self) -> bool:
        """Spend one retry; False when none is left."""
        if self.left == 0:
            return False
        self.left -= 1
        self.resends += 1
        return True


def upload_items(ch: Channel, items: tuple[MissionItem, ...], *, aircraft_id: str,
                 mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
                 timeout_s: float = TIMEOUT_S, item_timeout_s: float = ITEM_TIMEOUT_S,
                 retries: int = RETRIES) -> TransferStats:
    """Upload `items` (seq 0..n-1) to the vehicle on `ch`; MissionUploadError on failure."""
    n = len(items)
    if [i.seq for i in items] != list(range(n)) or \
            any(i.mission_type != mission_type for i in items):
        raise MissionUploadError(aircraft_id, "MAV_MISSION_INVALID_SEQUENCE", None,
                                 "items must have seq 0..n-1 and the upload's mission_type")
    start = time.monotonic()
    ch.drain()
    count_msg = wire.mission_count_message(n, mission_type, ch.sysid, ch.compid)
    ch.send(count_msg)
    last, last_seq, highest, requests = count_msg, None, -1, 0
    w = _Waiter(retries)
    w.arm(timeout_s)

    def timed_out() -> MissionUploadError:
        seq = 0 if last_seq is None else min(highest + 1, n - 1)
        what = "MISSION_REQUEST" if highest < n - 1 else "MISSION_ACK"
        return MissionUploadError(aircraft_id, TIMEOUT, seq,
                                  f"no {what} after {retries} retries "
                                  f"({highest + 1}/{n} items requested)"
                                  f"{ch.link.signing_diagnosis()}")

    while True:
        rec = _next_record(ch, w, last, timeout_s if last_seq is None else item_timeout_s,
                           timed_out)
        if isinstance(rec, wire.MissionRequest) and rec.mission_type == mission_type:
            if not 0 <= rec.seq < n:
                raise MissionUploadError(aircraft_id, "MAV_MISSION_INVALID_SEQUENCE", rec.seq,
                                         f"vehicle requested seq {rec.seq} of a {n}-item "
                                         "mission")
            requests += 1
            last, last_seq = wire.mission_item_message(items[rec.seq], ch.sysid, ch.compid), \
                rec.seq
            ch.send(last)
            if rec.seq > highest:
                highest = rec.seq
                w.progress()
            w.arm(item_timeout_s)
        elif isinstance(rec, wire.MissionAck) and rec.mission_type == mission_type:
            name = wire.result_name(rec.result)
            done = highest == n - 1
            if rec.result == mavlink.MAV_MISSION_ACCEPTED:
                if done:
                    return TransferStats(time.monotonic() - start, w.resends, requests)
                raise MissionUploadError(aircraft_id, name, max(highest, 0),
                                         f"vehicle accepted after only {highest + 1} of {n} "
                                         "items (partial upload)")
            if done and w.resends and last_seq == n - 1:
                return TransferStats(time.monotonic() - start, w.resends, requests,
                                     ack_uncertain=name)
            raise MissionUploadError(aircraft_id, name, last_seq,
                                     f"vehicle rejected the upload ({highest + 1}/{n} items "
                                     "requested)")


@dataclass
class DownloadProgress:
    """What a download read so far: the vehicle's count and the items 0..k-1."""

    count: int | None = None
    items: list = field(default_factory=list)


def download_items(ch: Channel, *, aircraft_id: str,
                   mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
                   timeout_s: float = TIMEOUT_S, item_timeout_s: float = ITEM_TIMEOUT_S,
                   retries: int = RETRIES, progress: DownloadProgress | None = None,
                   ) -> tuple[tuple[MissionItem, ...], TransferStats]:
    """Read the vehicle's mission back; MissionUploadError on timeout or error ACK.

    With `progress` (kept by the caller across attempts) the items read are recorded there,
    and a download restarted after a timeout continues after them if the count is the same."""
    start = time.monotonic()
    ch.drain()
    w = _Waiter(retries)
    progress = DownloadProgress() if progress is None else progress
    request = wire.mission_request_list_message(mission_type, ch.sysid, ch.compid)
    count = _exchange(ch, request, w, timeout_s, aircraft_id, None, "MISSION_COUNT",
                      lambda r: isinstance(r, wire.MissionCount)
                      and r.mission_type == mission_type, mission_type).count
    if progress.count != count:
        progress.count, progress.items = count, []
    items = progress.items
    first = len(items)
    for seq in range(first, count):
        w.progress()
        request = wire.mission_request_int_message(seq, mission_type, ch.sysid, ch.compid)
        items.append(_exchange(ch, request, w, item_timeout_s, aircraft_id, seq,
                               "MISSION_ITEM_INT",
                               lambda r, s=seq: isinstance(r, MissionItem) and r.seq == s
                               and r.mission_type == mission_type, mission_type))
    ch.send(wire.mission_ack_message(mavlink.MAV_MISSION_ACCEPTED, mission_type, ch.sysid,
                                     ch.compid))
    return tuple(items), TransferStats(time.monotonic() - start, w.resends,
                                       count - first + 1)


def _exchange(ch, request, w: _Waiter, timeout_s, aircraft_id, seq, expected, wanted,
              mission_type):
    """Send `request` and return the first record `wanted` accepts, resending on timeout."""
    def timed_out() -> MissionUploadError:
        return MissionUploadError(aircraft_id, TIMEOUT, seq,
                                  f"no {expected} after {w.retries} retries (download)"
                                  f"{ch.link.signing_diagnosis()}")

    ch.send(request)
    w.arm(timeout_s)
    while True:
        rec = _next_record(ch, w, request, timeout_s, timed_out)
        if wanted(rec):
            return rec
        elif isinstance(rec, wire.MissionAck) and rec.mission_type == mission_type \
                and rec.result != mavlink.MAV_MISSION_ACCEPTED:
            raise MissionUploadError(aircraft_id, wire.result_name(rec.result), seq,
                                     "vehicle aborted the download")


def _next_record(ch, w: _Waiter, resend, rearm_s: float, timed_out):
    """The vehicle's next record; on each timeout send `resend` again and wait `rearm_s` [s]
    more, until the retries are spent: then raise `timed_out()`."""
    while True:
        rec = ch.get(w.remaining())
        if rec is not None:
            return rec
        if w.remaining() > 0:
            continue
        if not w.retry():
            raise timed_out()
        ch.send(resend)
        w.arm(rearm_s)


def compare_items(sent: tuple[MissionItem, ...], received: tuple[MissionItem, ...], *,
                  aircraft_id: str, has_home: bool, dialect: str = "generic",
                  note: str = "") -> None:
    """Raise MissionUploadError('mismatch') unless `received` is what the vehicle keeps of
    `sent`, item by item.

    Every field must equal either the value sent (a vehicle that stores items verbatim) or
    the value the dialect's autopilot stores (`salvo.ardupilot_mission.STORAGE_MODELS`: for
    ArduPilot its frames, the fields it does not keep, its quantisation; for other dialects
    the value sent). `current` is not compared: on download it is the vehicle's active item,
    not content. With `has_home`, seq 0 (the ArduPilot home, which the vehicle replaces by its
    own) is only required to be a NAV_WAYPOINT. The error names aircraft, seq and the first
    field that differs with the value sent, the value expected stored and the one received."""
    suffix = f" (upload ACK was {note})" if note else ""
    model = STORAGE_MODELS.get(dialect, identity)
    if len(received) != len(sent):
        raise MissionUploadError(aircraft_id, "mismatch", None,
                                 f"vehicle holds {len(received)} items, {len(sent)} were sent"
                                 f"{suffix}")
    for a, b in zip(sent, received, strict=True):
        if has_home and a.seq == 0:
            if b.command != a.command:
                raise MissionUploadError(aircraft_id, "mismatch", 0,
                                         f"home item is {wire.command_name(b.command)}{suffix}")
            continue
        try:
            stored = model(a)
        except UnstorableItem:
            stored = a
        for name in a.differences(b, ignore=("current",), names_only=True):
            expected, got = getattr(stored, name), getattr(b, name)
            if wire.same_value(expected, got):
                continue
            raise MissionUploadError(
                aircraft_id, "mismatch", a.seq,
                f"read back differs: {name}: sent {getattr(a, name)!r}, {dialect} stores "
                f"{expected!r}, received {got!r}{suffix}")


def upload_verified(ch: Channel, items: tuple[MissionItem, ...], *, aircraft_id: str,
                    has_home: bool, dialect: str = "generic", attempts: int = 3,
                    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
                    timeout_s: float = TIMEOUT_S, item_timeout_s: float = ITEM_TIMEOUT_S,
                    retries: int = RETRIES) -> UploadResult:
    """Upload, read back and compare. An upload that timed out is started over, up to
    `attempts` times; a download until `attempts` restarts in a row read no new item.
    Durations in the result span all attempts (resends: the last attempt's). The read-back
    is compared against what `dialect`'s autopilot stores (`compare_items`). Raises
    MissionUploadError naming aircraft, item and result."""
    opts = {"aircraft_id": aircraft_id, "mission_type": mission_type, "timeout_s": timeout_s,
            "item_timeout_s": item_timeout_s, "retries": retries}
    tries = [0]

    def again(transfer):
        for attempt in range(1, attempts + 1):
            tries[0] += 1
            try:
                return transfer()
            except MissionUploadError as exc:
                if exc.result != TIMEOUT or attempt == attempts:
                    raise
        raise AssertionError("unreachable: the last attempt returns or raises")

    t0 = time.monotonic()
    up = again(lambda: upload_items(ch, items, **opts))
    up = replace(up, duration_s=time.monotonic() - t0)  # all attempts
    t1 = time.monotonic()
    progress, stalled = DownloadProgress(), 0
    while True:
        tries[0] += 1
        before = (progress.count, len(progress.items))
        try:
            received, down = download_items(ch, progress=progress, **opts)
            break
        except MissionUploadError as exc:
            if exc.result != TIMEOUT:
                raise
            stalled = stalled + 1 if (progress.count, len(progress.items)) == before else 0
            if stalled >= attempts:
                raise
    down = replace(down, duration_s=time.monotonic() - t1)
    compare_items(items, received, aircraft_id=aircraft_id, has_home=has_home,
                  dialect=dialect, note=up.ack_uncertain or "")
    return UploadResult(aircraft_id, len(items), tries[0], up, down)


def command(ch: Channel, cmd: int, params: tuple[float, ...] = (), *, aircraft_id: str,
            timeout_s: float = 1.0, retries: int = 3) -> float:
    """Send COMMAND_LONG until its COMMAND_ACK; return the local monotonic time [s] the
    accepted ACK arrived. Resends carry an incremented `confirmation`."""
    return _until_accepted(
        ch, cmd, lambda confirmation: wire.command_long_message(cmd, params, confirmation,
                                                                ch.sysid, ch.compid),
        aircraft_id=aircraft_id, timeout_s=timeout_s, retries=retries)


def command_int(ch: Channel, cmd: int, frame: int, params: tuple[float, ...], x: int, y: int,
                z: float, *, aircraft_id: str, timeout_s: float = 1.0, retries: int = 3) -> float:
    """Send COMMAND_INT until its accepting COMMAND_ACK (as `command`); the local monotonic
    time [s] the ACK arrived."""
    return _until_accepted(
        ch, cmd, lambda _: wire.command_int_message(cmd, frame, params, x, y, z, ch.sysid,
                                                    ch.compid),
        aircraft_id=aircraft_id, timeout_s=timeout_s, retries=retries)


def _until_accepted(ch: Channel, cmd: int, message, *, aircraft_id: str, timeout_s: float,
                    retries: int) -> float:
    """Send `message(attempt)` until a COMMAND_ACK of `cmd` accepts it (IN_PROGRESS waits on,
    any other result raises CommandError); each attempt waits timeout_s [s]."""
    ch.drain()
    for attempt in range(retries + 1):
        ch.send(message(attempt))
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            rec = ch.get(left)
            if isinstance(rec, wire.CommandAck) and rec.command == cmd:
                if rec.result == mavlink.MAV_RESULT_ACCEPTED:
                    return time.monotonic()
                if rec.result != mavlink.MAV_RESULT_IN_PROGRESS:
                    raise CommandError(aircraft_id, cmd, wire.command_result_name(rec.result))
    raise CommandError(aircraft_id, cmd, f"{TIMEOUT} after {retries} retries"
                                         f"{ch.link.signing_diagnosis()}")


def read_param(ch: Channel, name: str, *, aircraft_id: str, timeout_s: float = 1.0,
               retries: int = 3) -> float:
    """PARAM_REQUEST_READ `name` until its PARAM_VALUE; return the value. CommandError-like
    SalvoError when the vehicle does not answer."""
    ch.drain()
    for _ in range(retries + 1):
        ch.send(wire.param_request_read_message(name, ch.sysid, ch.compid))
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            rec = ch.get(left)
            if isinstance(rec, wire.ParamValue) and rec.name == name:
                return float(rec.value)
    raise SalvoError(f"{aircraft_id}: parameter {name} not answered after {retries} retries"
                     f"{ch.link.signing_diagnosis()}")
