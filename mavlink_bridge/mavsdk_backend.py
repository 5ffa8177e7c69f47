"""MAVSDK backend: the same verified upload and synchronized start through `mavsdk`
(cmavsdk-based, MissionRaw + Action), chosen with ``--backend mavsdk``.

One Mavsdk instance per aircraft (ground-station component). Connection URLs are the
pymavlink ones (``udpin:0.0.0.0:14550``), turned into MAVSDK's (``udpin://0.0.0.0:14550``).
Upload = MissionRaw.upload_mission; it is verified by MissionRaw.download_mission and the same
item-by-item comparison as the pymavlink backend (MAVSDK keeps the spec's timeouts itself).
Start = Action.arm on all, then MissionRaw.start_mission on all behind a barrier (a mode change
to the mission mode) and, with `release_by_command`, MAV_CMD_MISSION_START through MAVSDK's
MavlinkDirect plugin (COMMAND_LONG, retransmitted by MAVSDK until its COMMAND_ACK; a refusal
is reported by its MAV_RESULT name). MAVSDK reports its own result names (MissionRawResult);
errors carry the MAV_MISSION_RESULT name the vehicle must have sent where MAVSDK's mapping is
one-to-one (`MISSION_RESULTS`), with MAVSDK's name alongside, so both backends fail alike.
"""

from __future__ import annotations

import datetime as dt
import threading
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor

from mavlink_bridge import wire
from mavlink_bridge.fleet import Endpoint, FleetError, StartReport
from mavlink_bridge.link import LinkError
from mavlink_bridge.mission import Mission
from mavlink_bridge.protocol import (
    TIMEOUT,
    CommandError,
    MissionUploadError,
    TransferStats,
    UploadResult,
    compare_items,
)
from mavlink_bridge.wire import MissionItem, mavlink
from salvo.errors import SalvoError

#: MissionRawResult name → the MAV_MISSION_RESULT (or protocol.TIMEOUT) it stands for.
MISSION_RESULTS = {
    "TOO_MANY_MISSION_ITEMS": "MAV_MISSION_NO_SPACE",
    "UNSUPPORTED": "MAV_MISSION_UNSUPPORTED",
    "DENIED": "MAV_MISSION_DENIED",
    "INVALID_SEQUENCE": "MAV_MISSION_INVALID_SEQUENCE",
    "INVALID_ARGUMENT": "MAV_MISSION_INVALID",
    "PROTOCOL_ERROR": "MAV_MISSION_ERROR",
    "ERROR": "MAV_MISSION_ERROR",
    "TRANSFER_CANCELLED": "MAV_MISSION_OPERATION_CANCELLED",
    "TIMEOUT": TIMEOUT,
}


def mission_result_name(mavsdk_result: str) -> str:
    """MissionRawResult name → MAV_MISSION_RESULT name (or 'timeout'), else 'MAVSDK NAME'."""
    return MISSION_RESULTS.get(mavsdk_result, f"MAVSDK {mavsdk_result}")


def mavsdk_url(url: str) -> str:
    """pymavlink connection string → MAVSDK connection URL."""
    scheme, sep, rest = url.partition(":")
    if not sep or scheme not in ("udpin", "udpout", "tcpin", "tcpout", "serial"):
        raise SalvoError(f"{url!r}: the mavsdk backend takes udpin:/udpout:/tcpin:/tcpout: "
                         "connections")
    return f"{scheme}://{rest}"


class MavsdkFleet:
    """MAVSDK systems for every aircraft; same `upload`/`start`/`close` as `fleet.Fleet`."""

    def __init__(self, endpoints: Sequence[Endpoint], *, heartbeat_timeout_s: float = 10.0):
        from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk

        self.instances = {}
        self.channels = {}
        try:
            for ep in endpoints:
                sdk = Mavsdk(Configuration.create_with_component_type(
                    ComponentType.GROUND_STATION))
                self.instances[ep.aircraft_id] = sdk
                result = sdk.add_any_connection(mavsdk_url(ep.url))
                if result != ConnectionResult.SUCCESS:
                    raise LinkError(f"{ep.aircraft_id}: cannot open {ep.url!r}: {result.name}")
                self.channels[ep.aircraft_id] = self._system(ep, sdk, heartbeat_timeout_s)
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _system(ep: Endpoint, sdk, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for system in sdk.get_systems():
                if system.has_autopilot() and ep.sysid in (None, system.get_system_id()):
                    return system
            time.sleep(0.05)
        raise LinkError(f"{ep.aircraft_id}: no heartbeat from "
                        f"{'any vehicle' if ep.sysid is None else f'system {ep.sysid}'} on "
                        f"{ep.url} within {timeout_s:g} s")

    def __enter__(self) -> MavsdkFleet:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for sdk in self.instances.values():
            sdk.destroy()
        self.instances = {}

    def _each(self, job) -> dict:
        with ThreadPoolExecutor(max_workers=len(self.channels)) as pool:
            futures = {aid: pool.submit(job, aid, s) for aid, s in self.channels.items()}
        errors = {aid: f.exception() for aid, f in futures.items() if f.exception()}
        if errors:
            for exc in errors.values():
                if not isinstance(exc, SalvoError):
                    raise exc
            raise FleetError(errors)
        return {aid: f.result() for aid, f in futures.items()}

    def upload(self, missions: Mapping[str, Mission]) -> dict[str, UploadResult]:
        """Verified uploads to all vehicles concurrently."""
        return self._each(lambda aid, s: _upload(aid, s, missions[aid]))

    def start(self, *, mode: str = "AUTO", release_by_command: bool,
              at_utc: dt.datetime | None = None) -> StartReport:
        """Arm all, then start all missions together (at `at_utc` if given)."""
        from mavsdk.plugins.action import Action, ActionError
        from mavsdk.plugins.mission_raw import MissionRaw, MissionRawError

        if mode != "AUTO":
            raise SalvoError("the mavsdk backend starts missions in the mission mode only; "
                             "use --backend pymavlink")

        def arm(aid, system):
            try:
                Action(system).arm()
            except ActionError as exc:
                raise CommandError(aid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                   exc.result.name) from None

        self._each(arm)
        barrier = threading.Barrier(len(self.channels))
        sent: dict[str, float] = {}

        def go(aid, system):
            plugin = MissionRaw(system)
            barrier.wait(timeout=10.0)
            if at_utc is not None:
                time.sleep(max(0.0, at_utc.timestamp() - time.time()))
            sent[aid] = time.monotonic()
            try:
                plugin.start_mission()
            except MissionRawError as exc:
                raise CommandError(aid, mavlink.MAV_CMD_MISSION_START,
                                   exc.result.name) from None
            if release_by_command:
                sent[aid] = time.monotonic()
                _mission_start(aid, system)
            return time.monotonic()

        acked = self._each(go)
        return StartReport(sent_at=sent, acked_at=acked,
                           clock_offsets_s=dict.fromkeys(self.channels))


def _mission_start(aid: str, system) -> None:
    """COMMAND_LONG MAV_CMD_MISSION_START (first item 0, last 0) via MavlinkDirect; waits for
    the final COMMAND_ACK and raises CommandError unless it is MAV_RESULT_ACCEPTED."""
    import json

    from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage

    sysid = system.get_system_id()
    fields = {"target_system": sysid, "target_component": 1,
              "command": mavlink.MAV_CMD_MISSION_START, "confirmation": 0,
              **{f"param{k}": 0.0 for k in range(1, 8)}}
    msg = MavlinkMessage(message_name="COMMAND_LONG", system_id=0, component_id=0,
                         target_system_id=sysid, target_component_id=1,
                         fields_json=json.dumps(fields))
    direct = MavlinkDirect(system)
    try:
        ack = direct.send_command(msg)
    except MavlinkDirectError as exc:
        what = TIMEOUT if exc.result.name == "TIMEOUT" else f"MAVSDK {exc.result.name}"
        raise CommandError(aid, mavlink.MAV_CMD_MISSION_START, what) from None
    finally:
        direct.destroy()
    result = json.loads(ack.fields_json or "{}").get("result")
    if result != mavlink.MAV_RESULT_ACCEPTED:
        raise CommandError(aid, mavlink.MAV_CMD_MISSION_START,
                           "no result" if result is None else wire.command_result_name(result))


def _upload(aid: str, system, mission: Mission) -> UploadResult:
    from mavsdk.plugins.mission_raw import MissionItem as SdkItem
    from mavsdk.plugins.mission_raw import MissionRaw, MissionRawError

    plugin = MissionRaw(system)
    fields = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2",
              "param3", "param4", "x", "y", "z", "mission_type")
    t0 = time.monotonic()
    try:
        plugin.upload_mission([SdkItem(**{f: getattr(i, f) for f in fields})
                               for i in mission.items])
        t1 = time.monotonic()
        received = tuple(MissionItem(**{f: getattr(i, f) for f in fields})
                         for i in plugin.download_mission())
    except MissionRawError as exc:
        raise MissionUploadError(aid, mission_result_name(exc.result.name), None,
                                 f"MissionRaw transfer failed (MAVSDK {exc.result.name})"
                                 ) from None
    t2 = time.monotonic()
    compare_items(mission.items, received, aircraft_id=aid, has_home=mission.has_home,
                  dialect=mission.dialect)
    return UploadResult(aid, len(mission.items), 2, TransferStats(t1 - t0, 0, len(received)),
                        TransferStats(t2 - t1, 0, len(received) + 1))
