"""Uploads through seeded link emulators (`harness.linkem.Relay`, real UDP on 127.0.0.1): three
vehicles under 30 % loss each way with duplicates and reordering, an upload cut mid-way (the
vehicle keeps its old mission), and the 152-item upload under loss."""

from __future__ import annotations

import contextlib
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from bridge_helpers import RELEASE, free_port
from harness.linkem import Impairment, Relay
from mavlink_bridge.fleet import Fleet, FleetError, parse_connect
from mavlink_bridge.link import Link
from mavlink_bridge.mission import build_missions
from mavlink_bridge.protocol import MissionUploadError, download_items, upload_verified
from mavlink_bridge.wire import MissionItem
from peer import ITEM_FIELDS

LOSSY = Impairment(loss=0.3, dup=0.1, reorder=0.2)


def _tuples(items):
    return [tuple(getattr(i, f) for f in ITEM_FIELDS) for i in items]


def _waypoints(n: int, z0: float = 30.0) -> tuple[MissionItem, ...]:
    return tuple(MissionItem(seq=k, frame=6, command=16, param2=1.0, param4=k * 0.1,
                             x=-353632610 + 37 * k, y=1491652300 - 11 * k, z=z0 + k / 8)
                 for k in range(n))


@contextlib.contextmanager
def _relays(n, impairment, seed):
    """n relays, each forwarding to its own free GCS port: yields [(relay, gcs_port)]."""
    made = []
    try:
        for k in range(n):
            port = free_port()
            made.append((Relay(("127.0.0.1", 0), ("127.0.0.1", port), impairment=impairment,
                               seed=seed + k).start(), port))
        yield made
    finally:
        for relay, _ in made:
            relay.stop()


def test_three_vehicles_under_30_percent_loss_each_way(plan, peers):
    missions = build_missions(plan, release_utc=RELEASE)
    ids = list(missions)
    with _relays(3, LOSSY, seed=11) as relays:
        vehicles = [peers(relay.listen_address[1], sysid=k + 1)
                    for k, (relay, _) in enumerate(relays)]
        specs = [parse_connect(f"{aid}=udpin:127.0.0.1:{port}")
                 for aid, (_, port) in zip(ids, relays, strict=True)]
        t0 = time.monotonic()
        with Fleet(specs, heartbeat_timeout_s=5.0) as fleet:
            try:
                results = fleet.upload(missions)
                errors = {}
            except FleetError as exc:
                results, errors = {}, exc.errors
        wall = time.monotonic() - t0
        stats = {name: st for relay, _ in relays for name, st in relay.stats.items()}
    for aid, v in zip(ids, vehicles, strict=True):
        sent = _tuples(missions[aid].items)
        if aid in errors:
            exc = errors[aid]
            assert isinstance(exc, MissionUploadError) and exc.result in ("timeout",
                                                                          "mismatch")
            assert str(exc).startswith(f"{aid}: ") and "\n" not in str(exc)
            assert v.items in ([], sent)  # never a partial mission
        else:
            assert v.items == sent
    for aid, r in results.items():
        print(f"{aid}: {r.n_items} items, upload {r.upload.duration_s:.2f} s + read-back "
              f"{r.download.duration_s:.2f} s, {r.attempts} transfers")
    print(f"3 vehicles under 30 % loss each way: {wall:.2f} s wall; errors: {errors or 'none'}")
    assert sum(s.dropped for s in stats.values()) > 0 and wall < 60.0
    assert not errors  # with these seeds every vehicle gets its mission


@pytest.mark.parametrize("cut_after", [3, 25])
def test_interrupted_upload_keeps_the_old_mission(peers, cut_after):
    old, new = _waypoints(8, z0=50.0), _waypoints(40)
    link = Link("udpin:127.0.0.1:0")
    try:
        relay = Relay(("127.0.0.1", 0), ("127.0.0.1", link.local_port)).start()
        vehicle = peers(relay.listen_address[1])
        ch = link.wait_vehicle(sysid=1, timeout_s=5.0)
        upload_verified(ch, old, aircraft_id="A1", has_home=False)
        assert vehicle.items == _tuples(old)
        done = threading.Event()

        def cut():  # stop the relay once the vehicle holds `cut_after` new items
            while not done.is_set():
                r = vehicle._receiving
                if r is not None and r[2] >= cut_after:
                    relay.stop()
                    return
                time.sleep(0.001)

        cutter = threading.Thread(target=cut, daemon=True)
        cutter.start()
        t0 = time.monotonic()
        with pytest.raises(MissionUploadError) as info:
            upload_verified(ch, new, aircraft_id="A1", has_home=False, attempts=1)
        elapsed = time.monotonic() - t0
        done.set()
        cutter.join(timeout=2.0)
        assert info.value.result == "timeout" and info.value.seq >= cut_after
        assert str(info.value).startswith("A1: item ") and "no MISSION_REQUEST" in str(info.value)
        assert elapsed < 0.25 * 6 + 1.0  # 5 retries of the last item, then give up
        assert vehicle.items == _tuples(old) and vehicle.log.completed_uploads == 1

        # reconnect through a new relay: the vehicle still holds the old mission
        with Relay(("127.0.0.1", 0), ("127.0.0.1", link.local_port)) as again:
            vehicle.gcs = again.listen_address
            link.wait_vehicle(sysid=1, timeout_s=5.0)
            time.sleep(0.3)  # heartbeats re-learn the vehicle's address
            items, _ = download_items(ch, aircraft_id="A1")
        assert items == old
    finally:
        link.close()


def _upload_152(peers, seed):
    items = _waypoints(152)
    link = Link("udpin:127.0.0.1:0")
    try:
        with Relay(("127.0.0.1", 0), ("127.0.0.1", link.local_port),
                   impairment=Impairment(loss=0.3, dup=0.1, reorder=0.3), seed=seed) as relay:
            vehicle = peers(relay.listen_address[1])
            ch = link.wait_vehicle(sysid=1, timeout_s=5.0)
            t0 = time.monotonic()
            try:
                r = upload_verified(ch, items, aircraft_id="A1", has_home=False)
            except MissionUploadError as exc:
                assert exc.result in ("timeout", "mismatch")
                assert vehicle.items in ([], _tuples(items))
                return None, time.monotonic() - t0
            assert vehicle.items == _tuples(items)
            return r, time.monotonic() - t0
    finally:
        link.close()


@pytest.mark.slow
def test_152_items_under_30_percent_loss_through_linkem(peers):
    with ThreadPoolExecutor(max_workers=2) as pool:
        outcomes = list(pool.map(lambda s: _upload_152(peers, s), (1, 2)))
    for r, wall in outcomes:
        if r is not None:
            print(f"152 items: upload {r.upload.duration_s:.1f} s + read-back "
                  f"{r.download.duration_s:.1f} s = {wall:.1f} s ({r.attempts} transfers)")
        assert wall < 120.0
    assert all(r is not None for r, _ in outcomes)


def test_read_back_resumes_after_a_timeout(peers):
    """A download that exhausts its retries mid-way goes on from the first missing item."""
    items = _waypoints(30)
    link = Link("udpin:127.0.0.1:0")
    try:
        vehicle = peers(link.local_port)
        ch = link.wait_vehicle(sysid=1, timeout_s=5.0)
        upload_verified(ch, items, aircraft_id="A1", has_home=False)
        from mavlink_bridge.protocol import DownloadProgress

        progress = DownloadProgress()

        def mute_after_10():
            deadline = time.monotonic() + 5.0
            while len(progress.items) < 10 and time.monotonic() < deadline:
                time.sleep(0.0005)
            vehicle.faults.silent = True

        watcher = threading.Thread(target=mute_after_10, daemon=True)
        watcher.start()
        with pytest.raises(MissionUploadError, match="timeout"):
            download_items(ch, aircraft_id="A1", progress=progress, retries=1)
        watcher.join(timeout=5.0)
        assert 10 <= len(progress.items) < 30
        resumed_from = len(progress.items)
        vehicle.faults.silent = False
        got, stats = download_items(ch, aircraft_id="A1", progress=progress)
        assert got == items and stats.requests == 30 - resumed_from + 1
    finally:
        link.close()
