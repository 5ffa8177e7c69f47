"""Link stage: one pymavlink connection with a receive thread, demultiplexed by system id.

A `Link` owns a connection string (e.g. ``udpin:0.0.0.0:14550``); several vehicles may share
it (one UDP port, several system ids). Each vehicle is reached through a `Channel`: its
transactional records (mission protocol, COMMAND_ACK) are queued, its telemetry (heartbeat,
position, UTC clock) is kept as the latest value. The link sends a GCS heartbeat at 1 Hz to
every vehicle it has heard.
"""

from __future__ import annotations

import queue
import select
import threading
import time
from dataclasses import dataclass, replace

from mavlink_bridge import wire
from mavlink_bridge.wire import mavutil
from salvo import signing
from salvo.errors import SalvoError

#: Records queued for the protocol clients; everything else is telemetry.
_TRANSACTIONAL = (wire.MissionRequest, wire.MissionCount, wire.MissionAck, wire.MissionItem,
                  wire.CommandAck, wire.ParamValue)
HEARTBEAT_PERIOD_S = 1.0
POLL_S = 0.02


class LinkError(SalvoError):
    """A connection cannot be opened or a vehicle was not heard."""


@dataclass(frozen=True)
class Telemetry:
    """Latest telemetry from one vehicle; times are local `time.monotonic()` [s]."""

    heartbeat: wire.Heartbeat | None = None
    heartbeat_at: float | None = None
    position: wire.GlobalPosition | None = None
    position_at: float | None = None
    clock_offset_s: float | None = None
    mission_seq: int | None = None
    #: the vehicle's UTC − its boot time [s] (SYSTEM_TIME: time_unix − time_boot), so
    #: time_boot + this is UTC on the vehicle's (GPS) clock; None until heard
    boot_to_unix_s: float | None = None
    #: the autopilot's wind estimate (WIND), None until one is heard
    wind: wire.Wind | None = None
    last_rx_at: float | None = None


class Channel:
    """The link to one vehicle (system id, autopilot component)."""

    def __init__(self, link: Link, sysid: int, compid: int = 1):
        self.link = link
        self.sysid = sysid
        self.compid = compid
        self.records: queue.Queue = queue.Queue()
        self.telemetry = Telemetry()
        self.positions: list[wire.GlobalPosition] | None = None
        self.tlog = None

    def start_tlog(self, path) -> None:
        """Log every frame from and to this vehicle as a tlog at `path` (`mavlink_bridge.tlog`:
        written atomically when the link closes or `stop_tlog` is called)."""
        from mavlink_bridge.tlog import TlogWriter

        self.stop_tlog()
        self.tlog = TlogWriter(path)

    def stop_tlog(self):
        """Close the tlog (renamed into place); returns its path or None."""
        tlog, self.tlog = self.tlog, None
        return tlog.close() if tlog is not None else None

    def record_positions(self) -> list[wire.GlobalPosition]:
        """Keep every GLOBAL_POSITION_INT from now on (the list is returned and filled)."""
        self.positions = []
        return self.positions

    def send(self, msg) -> None:
        """Send a pymavlink message built by `wire` to this vehicle."""
        self.link.send(self.sysid, msg)
        tlog = self.tlog
        if tlog is not None:
            tlog.write(msg.get_msgbuf())

    def get(self, timeout_s: float):
        """Next transactional record, or None after `timeout_s` [s]."""
        try:
            return self.records.get(timeout=max(timeout_s, 0.0))
        except queue.Empty:
            return None

    def drain(self) -> None:
        """Forget queued records (stale answers of an earlier transaction)."""
        while True:
            try:
                self.records.get_nowait()
            except queue.Empty:
                return


class Link:
    """One MAVLink connection shared by the channels of the vehicles behind it."""

    def __init__(self, url: str, *, source_system: int = 255, source_component: int = 190,
                 signing_key: bytes | None = None, signing_link_id: int | None = None):
        """With `signing_key` (32 bytes) every frame sent is MAVLink 2 signed and every frame
        received must carry a valid signature (see `salvo.signing` for link ids and
        timestamps); `signing_link_id` pins the link id (default: pymavlink's counter)."""
        self.url = url
        if signing_key is not None and len(signing_key) != signing.KEY_BYTES:
            raise LinkError(f"{url}: signing key has {len(signing_key)} bytes, "
                            f"expected {signing.KEY_BYTES}")
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=source_system,
                                                   source_component=source_component)
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {url!r}: {exc}") from None
        self.signing_key = signing_key
        self.signing_stats = signing.SigningStats()
        if signing_key is not None:
            self.conn.setup_signing(bytes(signing_key), sign_outgoing=True,
                                    allow_unsigned_callback=None,
                                    initial_timestamp=signing.signing_timestamp(),
                                    link_id=signing_link_id)
            signing.install_checker(self.conn.mav, self.signing_stats)
        self._lock = threading.Lock()
        self._channels: dict[int, Channel] = {}
        self._addresses: dict[int, tuple] = {}
        self._heard = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"link {url}", daemon=True)
        self._thread.start()

    @property
    def local_port(self) -> int:
        """The UDP port this link is bound to (udpin), e.g. after binding port 0."""
        return self.conn.port.getsockname()[1]

    def channel(self, sysid: int) -> Channel:
        with self._heard:
            if sysid not in self._channels:
                self._channels[sysid] = Channel(self, sysid)
            return self._channels[sysid]

    def wait_vehicle(self, *, sysid: int | None = None, timeout_s: float = 10.0) -> Channel:
        """Channel of the vehicle `sysid` (or of the first vehicle heard) once a heartbeat
        arrived; LinkError after `timeout_s` [s]."""
        deadline = time.monotonic() + timeout_s
        with self._heard:
            while True:
                heard = [c for c in self._channels.values() if c.telemetry.heartbeat is not None
                         and (sysid is None or c.sysid == sysid)]
                if heard:
                    return heard[0]
                left = deadline - time.monotonic()
                if left <= 0:
                    who = "any vehicle" if sysid is None else f"system {sysid}"
                    raise LinkError(f"no heartbeat from {who} on {self.url} within "
                                    f"{timeout_s:g} s{self.signing_diagnosis()}")
                self._heard.wait(left)

    def send(self, sysid: int, msg) -> None:
        """Send to one vehicle. On a udpin port shared by several vehicles pymavlink would
        send to every client it has heard, so the client set is narrowed to the address
        this system id was last heard from for the duration of the send."""
        with self._lock:
            address = self._addresses.get(sysid)
            if address is None:
                self.conn.mav.send(msg)
                return
            clients = self.conn.clients
            self.conn.clients = {address}
            try:
                self.conn.mav.send(msg)
            finally:
                self.conn.clients = clients

    def signing_diagnosis(self) -> str:
        """'' or a '; …' clause saying which frames signing made this link drop (or that the
        vehicle signs and this link has no key) — appended to timeout errors."""
        st = self.signing_stats
        if self.signing_key is None:
            return ("; the vehicle signs its frames (MAVLink 2 signing) and no signing key "
                    "was given" if st.signed_unverified else "")
        parts = [f"{n} {what}" for n, what in (
            (st.bad_signature, "signed with another key (wrong signing key?)"),
            (st.unsigned, "unsigned (signing not enabled on the vehicle?)"),
            (st.replayed, "replayed or out of order"),
            (st.old_stream, "with a timestamp over a minute old")) if n]
        return f"; signing dropped frames: {', '.join(parts)}" if parts else ""

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()
        for ch in list(self._channels.values()):
            ch.stop_tlog()

    def _run(self) -> None:
        next_beat = 0.0
        fd = self.conn.port.fileno() if hasattr(self.conn, "port") else None
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_beat:
                next_beat = now + HEARTBEAT_PERIOD_S
                if self.signing_key is not None:  # an idle link must not fall behind
                    with self._lock:
                        sig = self.conn.mav.signing
                        sig.timestamp = max(sig.timestamp, signing.signing_timestamp())
                for sysid in list(self._channels):
                    self.send(sysid, wire.heartbeat_message())
            if fd is not None:
                ready, _, _ = select.select([fd], [], [], POLL_S)
                if not ready:
                    continue
            for msg, address in self._read():
                self._dispatch(msg, address)
            if fd is None:
                time.sleep(POLL_S)

    def _read(self) -> list:
        """Messages available now, with their source address on a udpin port (else None).

        On udpin the datagram is read here so each message's source is known (pymavlink
        keeps only a set of clients); other transports go through `recv_msg`."""
        out = []
        with self._lock:
            if getattr(self.conn, "udp_server", False):
                try:
                    data, address = self.conn.port.recvfrom(65535)
                except OSError:  # nothing there, or ICMP port unreachable: keep listening
                    return out
                self.conn.clients.add(address)
                self.conn.clients_last_alive[address] = time.time()
                return [(m, address) for m in self.conn.mav.parse_buffer(data) or []]
            while (msg := self.conn.recv_msg()) is not None:
                out.append((msg, None))
        return out

    def _dispatch(self, msg, address) -> None:
        if msg.get_type() == "BAD_DATA":
            if msg.reason == "Invalid signature" and not signing.is_signed_frame(msg.data):
                self.signing_stats.unsigned += 1
            return
        if self.signing_key is None and signing.is_signed_frame(msg.get_msgbuf()):
            self.signing_stats.signed_unverified += 1
        logged = self._channels.get(msg.get_srcSystem())
        if logged is not None and logged.tlog is not None:
            logged.tlog.write(msg.get_msgbuf())
        decoded = wire.decode(msg)
        if decoded is None:
            return
        sysid, _compid, record = decoded
        now = time.monotonic()
        if address is not None:
            self._addresses[sysid] = address
        ch = self.channel(sysid)
        t = ch.telemetry
        if isinstance(record, _TRANSACTIONAL):
            ch.records.put(record)
            ch.telemetry = replace(t, last_rx_at=now)
            return
        if isinstance(record, wire.Heartbeat):
            with self._heard:
                ch.telemetry = replace(t, heartbeat=record, heartbeat_at=now, last_rx_at=now)
                self._heard.notify_all()
        elif isinstance(record, wire.GlobalPosition):
            ch.telemetry = replace(t, position=record, position_at=now, last_rx_at=now)
            if ch.positions is not None:
                ch.positions.append(record)
        elif isinstance(record, wire.SystemTime) and record.unix_s > 0:
            ch.telemetry = replace(t, clock_offset_s=record.unix_s - time.time(),
                                    boot_to_unix_s=record.unix_s - record.boot_s,
                                    last_rx_at=now)
        elif isinstance(record, wire.Wind):
            ch.telemetry = replace(t, wind=record, last_rx_at=now)
        elif isinstance(record, wire.MissionCurrent):
            ch.telemetry = replace(t, mission_seq=record.seq, last_rx_at=now)
