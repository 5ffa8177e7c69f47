"""The MAVSDK backend against the scripted vehicle: same verified upload and start."""

from __future__ import annotations

import pytest

from bridge_helpers import RELEASE, free_port
from mavlink_bridge.fleet import FleetError, parse_connect
from mavlink_bridge.mission import build_missions
from mavlink_bridge.wire import mavlink
from peer import ITEM_FIELDS, Faults

pytest.importorskip("mavsdk")

from mavlink_bridge.mavsdk_backend import MavsdkFleet  # noqa: E402


def test_mavsdk_upload_verify_and_start(plan, peers):
    missions = build_missions(plan, release_utc=RELEASE)
    ports = {aid: free_port() for aid in ("A1", "A2")}
    vehicles = {aid: peers(p, sysid=k + 1) for k, (aid, p) in enumerate(ports.items())}
    endpoints = [parse_connect(f"{aid}=udpin:127.0.0.1:{p}") for aid, p in ports.items()]
    with MavsdkFleet(endpoints, heartbeat_timeout_s=10.0) as fleet:
        results = fleet.upload(missions)
        for aid, v in vehicles.items():
            assert v.items == [tuple(getattr(i, f) for f in ITEM_FIELDS)
                               for i in missions[aid].items]
            assert results[aid].n_items == len(missions[aid].items)
        report = fleet.start(release_by_command=False)
    assert all(v.armed for v in vehicles.values())
    assert report.skew_s < 0.05


def test_mavsdk_mission_start_release(plan, peers):
    missions = build_missions(plan, release_utc=RELEASE, dialect="px4")
    port = free_port()
    vehicle = peers(port, sysid=1, autopilot=mavlink.MAV_AUTOPILOT_PX4)
    with MavsdkFleet([parse_connect(f"A1=udpin:127.0.0.1:{port}")]) as fleet:
        fleet.upload({"A1": missions["A1"]})
        fleet.start(release_by_command=True)
    assert len(vehicle.log.commands[mavlink.MAV_CMD_MISSION_START]) >= 1


def test_mavsdk_result_names_map_to_mav_mission_result():
    from mavlink_bridge.mavsdk_backend import MISSION_RESULTS, mission_result_name

    assert mission_result_name("TOO_MANY_MISSION_ITEMS") == "MAV_MISSION_NO_SPACE"
    assert mission_result_name("BUSY") == "MAVSDK BUSY"
    names = {e.name for e in mavlink.enums["MAV_MISSION_RESULT"].values()}
    assert set(MISSION_RESULTS.values()) - {"timeout"} <= names


def test_mavsdk_error_ack_is_reported(plan, peers):
    missions = build_missions(plan, release_utc=RELEASE)
    port = free_port()
    peers(port, sysid=1, faults=Faults(error_at_seq=2))
    with MavsdkFleet([parse_connect(f"A1=udpin:127.0.0.1:{port}")]) as fleet, \
            pytest.raises(FleetError, match=r"^A1: mission: MAV_MISSION_NO_SPACE: .*\(MAVSDK "
                                            r"TOO_MANY_MISSION_ITEMS\)"):
        fleet.upload({"A1": missions["A1"]})
