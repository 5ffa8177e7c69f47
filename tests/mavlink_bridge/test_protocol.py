"""Mission protocol client against a scripted vehicle over real UDP sockets on 127.0.0.1."""

from __future__ import annotations

import time

import pytest

from bridge_helpers import RELEASE
from mavlink_bridge.mission import build_missions
from mavlink_bridge.protocol import MissionUploadError, download_items, upload_verified
from mavlink_bridge.wire import MissionItem, mavlink
from peer import ITEM_FIELDS, Faults

LOSSY = Faults(loss=0.3, duplicate=0.1, reorder=0.3, out_of_order=0.05, seed=7)


def _as_tuples(items):
    return [tuple(getattr(i, f) for f in ITEM_FIELDS) for i in items]


def _waypoints(n: int) -> tuple[MissionItem, ...]:
    return tuple(MissionItem(seq=k, frame=6, command=16, param2=1.0, param4=k * 0.1,
                             x=-353632610 + 37 * k, y=1491652300 - 11 * k, z=30.0 + k / 8)
                 for k in range(n))


@pytest.fixture(scope="module")
def mission(plan):
    return build_missions(plan, release_utc=RELEASE)["A2"]


def _connect(gcs, peers, **kw):
    vehicle = peers(gcs.local_port, **kw)
    return vehicle, gcs.wait_vehicle(sysid=vehicle.sysid, timeout_s=5.0)


@pytest.mark.parametrize("faults", [Faults(), Faults(legacy_requests=True),
                                    Faults(out_of_order=0.3, duplicate=0.3, reorder=0.5)],
                         ids=["clean", "legacy-request", "out-of-order+duplicates"])
def test_upload_reads_back_exactly(gcs, peers, mission, faults):
    vehicle, ch = _connect(gcs, peers, faults=faults)
    result = upload_verified(ch, mission.items, aircraft_id="A2", has_home=True)
    assert vehicle.items == _as_tuples(mission.items)
    items, _ = download_items(ch, aircraft_id="A2")
    assert items == mission.items
    assert result.n_items == len(mission.items)
    assert result.duration_s < 3.0


def test_upload_under_30_percent_loss_is_identical_or_fails_clearly(gcs, peers):
    items = _waypoints(12)
    vehicle, ch = _connect(gcs, peers, faults=LOSSY)
    t0 = time.monotonic()
    try:
        upload_verified(ch, items, aircraft_id="A1", has_home=False, attempts=3)
    except MissionUploadError as exc:
        assert exc.aircraft_id == "A1" and exc.result in ("timeout", "mismatch")
        assert str(exc).startswith("A1: ")
    else:
        assert vehicle.items == _as_tuples(items)
        vehicle.faults.loss = 0.0
        assert download_items(ch, aircraft_id="A1")[0] == items
    assert time.monotonic() - t0 < 3 * 2 * (1.5 + 12 * 6 * 0.25)


def test_error_ack_mid_upload_is_terminal_and_named(gcs, peers, mission):
    vehicle, ch = _connect(gcs, peers, faults=Faults(error_at_seq=5))
    with pytest.raises(MissionUploadError) as info:
        upload_verified(ch, mission.items, aircraft_id="A2", has_home=True)
    assert info.value.seq == 5 and info.value.result == "MAV_MISSION_NO_SPACE"
    assert str(info.value).startswith("A2: item 5: MAV_MISSION_NO_SPACE")
    assert vehicle.log.completed_uploads == 0


def test_silent_vehicle_times_out_in_bounded_time(gcs, peers):
    _, ch = _connect(gcs, peers, faults=Faults(silent=True))
    t0 = time.monotonic()
    with pytest.raises(MissionUploadError, match=r"A1: item 0: timeout: no MISSION_REQUEST"):
        upload_verified(ch, _waypoints(4), aircraft_id="A1", has_home=False, attempts=1,
                        timeout_s=0.2)
    elapsed = time.monotonic() - t0
    assert 6 * 0.2 - 0.05 <= elapsed <= 6 * 0.2 + 0.5  # one try + 5 retries, then give up


@pytest.mark.slow
def test_silent_vehicle_spec_timeouts(gcs, peers):
    _, ch = _connect(gcs, peers, faults=Faults(silent=True))
    t0 = time.monotonic()
    with pytest.raises(MissionUploadError, match="timeout"):
        upload_verified(ch, _waypoints(4), aircraft_id="A1", has_home=False, attempts=1)
    assert time.monotonic() - t0 <= 6 * 1.5 + 0.5


@pytest.mark.parametrize("faults, seq", [(Faults(store_only=60), None),
                                         (Faults(corrupt_seq=7), 7)],
                         ids=["silent-partial", "corrupted-item"])
def test_readback_mismatch_is_an_error(gcs, peers, faults, seq):
    _, ch = _connect(gcs, peers, faults=faults)
    with pytest.raises(MissionUploadError) as info:
        upload_verified(ch, _waypoints(100), aircraft_id="A3", has_home=False)
    assert info.value.result == "mismatch" and info.value.seq == seq
    assert "A3: " in str(info.value)


def test_premature_accept_is_a_partial_upload(gcs, peers):
    vehicle, ch = _connect(gcs, peers)
    vehicle.faults.error_at_seq = 3
    vehicle.faults.error_result = mavlink.MAV_MISSION_ACCEPTED
    with pytest.raises(MissionUploadError, match="A1: item 3: MAV_MISSION_ACCEPTED: .*partial"):
        upload_verified(ch, _waypoints(10), aircraft_id="A1", has_home=False)
