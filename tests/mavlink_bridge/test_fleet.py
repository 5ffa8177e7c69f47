"""Several scripted vehicles: concurrent verified uploads, synchronized start, skew."""

from __future__ import annotations

import datetime as dt
import time

import pytest

from bridge_helpers import RELEASE, free_port
from mavlink_bridge.fleet import Fleet, FleetError, parse_connect
from mavlink_bridge.mission import build_missions
from mavlink_bridge.wire import mavlink
from peer import ITEM_FIELDS, Faults


@pytest.fixture(scope="module")
def missions(plan):
    return build_missions(plan, release_utc=RELEASE)


def _tuples(items):
    return [tuple(getattr(i, f) for f in ITEM_FIELDS) for i in items]


@pytest.mark.parametrize("shared_port", [False, True], ids=["port-each", "one-port-3-sysids"])
def test_concurrent_upload_and_synchronized_start(peers, missions, shared_port):
    ids = list(missions)
    ports = [free_port()] * 3 if shared_port else [free_port() for _ in ids]
    vehicles = [peers(p, sysid=k + 1, clock_offset_s=0.01 * k) for k, p in enumerate(ports)]
    specs = [f"{aid}=udpin:127.0.0.1:{p}" + (f"#{k + 1}" if shared_port else "")
             for k, (aid, p) in enumerate(zip(ids, ports, strict=True))]
    with Fleet([parse_connect(s) for s in specs], heartbeat_timeout_s=5.0) as fleet:
        t0 = time.monotonic()
        results = fleet.upload(missions)
        upload_s = time.monotonic() - t0
        for aid, v in zip(ids, vehicles, strict=True):
            assert v.items == _tuples(missions[aid].items)
            assert results[aid].n_items == len(missions[aid].items)
        # concurrent: the three together take about as long as the slowest one
        assert upload_s < 1.5 * max(r.duration_s for r in results.values()) + 0.2
        report = fleet.start(release_by_command=True)
        time.sleep(0.3)  # let heartbeats bring the clock offsets in
    assert all(v.armed and v.custom_mode == 10 for v in vehicles)
    starts = [v.log.commands[mavlink.MAV_CMD_MISSION_START][0] for v in vehicles]
    assert max(starts) - min(starts) <= 0.05  # as received by the vehicles
    assert report.skew_s <= 0.05
    assert set(report.clock_offsets_s) == set(ids)


def test_start_at_an_instant(peers, missions):
    port = free_port()
    vehicle = peers(port, sysid=1)
    at = dt.datetime.now(dt.UTC) + dt.timedelta(seconds=0.5)
    with Fleet([parse_connect(f"A1=udpin:127.0.0.1:{port}")]) as fleet:
        fleet.upload({"A1": missions["A1"]})
        fleet.start(release_by_command=False, at_utc=at)
        wall = time.time()
    assert wall >= at.timestamp()
    assert mavlink.MAV_CMD_MISSION_START not in vehicle.log.commands
    assert vehicle.custom_mode == 10


def test_one_failing_vehicle_is_named(peers, missions):
    ports = [free_port(), free_port()]
    peers(ports[0], sysid=1)
    peers(ports[1], sysid=2, faults=Faults(error_at_seq=3,
                                            error_result=mavlink.MAV_MISSION_INVALID_PARAM2))
    specs = [f"A1=udpin:127.0.0.1:{ports[0]}", f"A2=udpin:127.0.0.1:{ports[1]}"]
    with Fleet([parse_connect(s) for s in specs]) as fleet, pytest.raises(FleetError) as info:
        fleet.upload(missions)
    assert str(info.value) == "A2: item 3: MAV_MISSION_INVALID_PARAM2: vehicle rejected the " \
                              "upload (4/13 items requested)"
    assert list(info.value.errors) == ["A2"]


def test_missing_vehicle_times_out():
    from mavlink_bridge.link import LinkError

    t0 = time.monotonic()
    with pytest.raises(LinkError, match="A1: no heartbeat"):
        Fleet([parse_connect(f"A1=udpin:127.0.0.1:{free_port()}")], heartbeat_timeout_s=0.3)
    assert time.monotonic() - t0 < 2.0
