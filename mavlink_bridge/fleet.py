"""Fleet stage: several vehicles at once — concurrent verified uploads, then arm, mode and
start all together, with the start skew measured.

Connections are `AIRCRAFT=URL` (e.g. ``A1=udpin:0.0.0.0:14550``); vehicles sharing one URL
(one UDP port, several system ids) give their system id as ``URL#SYSID``. Without a system id
the first vehicle heard on that URL is used.

Start: all vehicles are armed concurrently; then one thread per vehicle waits on a barrier
(and, with `at_utc`, until that wall-clock instant) and sends DO_SET_MODE AUTO and, when the
missions have no NAV_DELAY release (`release_by_command`), MISSION_START. The start skew is the
spread of the instants those last commands left this process (and `ack_spread_s` the spread of
their acknowledgements). With NAV_DELAY the release instant is absolute, so the vehicles'
clocks set the skew: `clock_offsets_s` reports each vehicle's SYSTEM_TIME − local UTC.
"""

from __future__ import annotations

import datetime as dt
import threading
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

from mavlink_bridge.link import Channel, Link, LinkError
from mavlink_bridge.mission import Mission
from mavlink_bridge.protocol import UploadResult, command, upload_verified
from mavlink_bridge.wire import mavlink
from salvo.errors import SalvoError

#: (autopilot, mode) → DO_SET_MODE params after base mode (custom main mode, sub mode).
MODES = {
    (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "AUTO"): (10,),
    (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "GUIDED"): (15,),
    (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "LOITER"): (12,),
    (mavlink.MAV_AUTOPILOT_PX4, "AUTO"): (4, 4),     # AUTO.MISSION
    (mavlink.MAV_AUTOPILOT_PX4, "GUIDED"): (6,),     # OFFBOARD
    (mavlink.MAV_AUTOPILOT_PX4, "LOITER"): (4, 3),   # AUTO.LOITER
}


class FleetError(SalvoError):
    """One or more vehicles failed; the message lists each aircraft's one-line error."""

    def __init__(self, errors: Mapping[str, Exception]):
        self.errors = dict(errors)
        super().__init__("; ".join(str(e) for e in self.errors.values()))


@dataclass(frozen=True)
class Endpoint:
    """Where one aircraft's vehicle is reached."""

    aircraft_id: str
    url: str
    sysid: int | None = None


def parse_connect(spec: str) -> Endpoint:
    """``A1=udpin:0.0.0.0:14550[#SYSID]`` → Endpoint."""
    name, sep, rest = spec.partition("=")
    url, hash_, sysid = rest.partition("#")
    if not sep or not name or not url or (hash_ and not sysid.isdigit()):
        raise SalvoError(f"--connect {spec!r}: expected AIRCRAFT=URL or AIRCRAFT=URL#SYSID")
    return Endpoint(name, url, int(sysid) if hash_ else None)


@dataclass(frozen=True)
class StartReport:
    """Synchronized start: local monotonic send/ack instants [s] per aircraft, their spreads
    [s] and each vehicle's clock offset [s] (None when it sends no SYSTEM_TIME)."""

    sent_at: dict[str, float]
    acked_at: dict[str, float]
    clock_offsets_s: dict[str, float | None]

    @property
    def skew_s(self) -> float:
        return max(self.sent_at.values()) - min(self.sent_at.values())

    @property
    def ack_spread_s(self) -> float:
        return max(self.acked_at.values()) - min(self.acked_at.values())


def mode_params(ch: Channel, mode: str, *, aircraft_id: str) -> tuple[float, ...]:
    """DO_SET_MODE params for `mode` on this vehicle's autopilot (from its heartbeat)."""
    autopilot = ch.telemetry.heartbeat.autopilot
    custom = MODES.get((autopilot, mode))
    if custom is None:
        raise SalvoError(f"{aircraft_id}: no {mode} mode known for MAV_AUTOPILOT {autopilot}")
    return (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *custom)


class Fleet:
    """Links to every aircraft's vehicle (one Link per distinct URL). Use as a context
    manager; `close()` closes the links."""

    def __init__(self, endpoints: Sequence[Endpoint], *, heartbeat_timeout_s: float = 10.0,
                 signing_key: bytes | None = None):
        """`signing_key` (32 bytes, e.g. from `signing.load_signing_key`): MAVLink 2 sign
        every link's frames and accept only validly signed ones."""
        self.endpoints = tuple(endpoints)
        self.links: dict[str, Link] = {}
        self.channels: dict[str, Channel] = {}
        try:
            for ep in self.endpoints:
                if ep.url not in self.links:
                    self.links[ep.url] = Link(ep.url, signing_key=signing_key)
            for ep in self.endpoints:
                try:
                    self.channels[ep.aircraft_id] = self.links[ep.url].wait_vehicle(
                        sysid=ep.sysid, timeout_s=heartbeat_timeout_s)
                except LinkError as exc:
                    raise LinkError(f"{ep.aircraft_id}: {exc}") from None
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for link in self.links.values():
            link.close()

    def _each(self, job) -> dict:
        """Run job(aircraft_id, channel) for all aircraft concurrently; FleetError if any
        raised (listing every failure), else the results by aircraft."""
        with ThreadPoolExecutor(max_workers=len(self.channels)) as pool:
            futures = {aid: pool.submit(job, aid, ch) for aid, ch in self.channels.items()}
        errors, results = {}, {}
        for aid, fut in futures.items():
            exc = fut.exception()
            if exc is None:
                results[aid] = fut.result()
            elif isinstance(exc, SalvoError):
                errors[aid] = exc
            else:
                raise exc
        if errors:
            raise FleetError(errors)
        return results

    def upload(self, missions: Mapping[str, Mission], **options) -> dict[str, UploadResult]:
        """Verified uploads to all vehicles concurrently (options as `upload_verified`)."""
        missing = [aid for aid in self.channels if aid not in missions]
        if missing:
            raise SalvoError(f"no mission for {', '.join(missing)}")
        return self._each(lambda aid, ch: upload_verified(
            ch, missions[aid].items, aircraft_id=aid, has_home=missions[aid].has_home,
            **options))

    def upload_fence(self, items, *, enable: bool = True, **options) -> dict[str, UploadResult]:
        """The same fence items (mission_type FENCE) to every vehicle, verified by read-back
        like a mission (no home item), then, with `enable`, MAV_CMD_DO_FENCE_ENABLE 1 (the
        breach action is the vehicle's FENCE_ACTION)."""
        def job(aid, ch):
            result = upload_verified(ch, items, aircraft_id=aid, has_home=False,
                                     mission_type=mavlink.MAV_MISSION_TYPE_FENCE, **options)
            if enable:
                command(ch, mavlink.MAV_CMD_DO_FENCE_ENABLE, (1,), aircraft_id=aid)
            return result

        return self._each(job)

    def set_mode(self, mode: str) -> None:
        """DO_SET_MODE on every vehicle concurrently."""
        self._each(lambda aid, ch: command(ch, mavlink.MAV_CMD_DO_SET_MODE,
                                           mode_params(ch, mode, aircraft_id=aid),
                                           aircraft_id=aid))

    def start(self, *, mode: str = "AUTO", release_by_command: bool,
              at_utc: dt.datetime | None = None) -> StartReport:
        """Arm all, then switch all to `mode` together (and send MISSION_START when
        `release_by_command`), at `at_utc` if given. Returns the measured skew."""
        self._each(lambda aid, ch: command(ch, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,),
                                           aircraft_id=aid))
        barrier = threading.Barrier(len(self.channels))
        sent: dict[str, float] = {}

        def go(aid: str, ch: Channel) -> float:
            params = mode_params(ch, mode, aircraft_id=aid)
            barrier.wait(timeout=10.0)
            if at_utc is not None:
                time.sleep(max(0.0, at_utc.timestamp() - time.time()))
            sent[aid] = time.monotonic()
            acked = command(ch, mavlink.MAV_CMD_DO_SET_MODE, params, aircraft_id=aid)
            if release_by_command:
                sent[aid] = time.monotonic()
                acked = command(ch, mavlink.MAV_CMD_MISSION_START, (0, 0), aircraft_id=aid)
            return acked

        acked = self._each(go)
        return StartReport(sent_at=sent, acked_at=acked, clock_offsets_s={
            aid: ch.telemetry.clock_offset_s for aid, ch in self.channels.items()})
