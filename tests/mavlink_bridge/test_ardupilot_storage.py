"""Verified upload against what ArduPlane stores: the model reproduces a real ArduPlane SITL
read-back, an ArduPilot-style read-back passes, a truly different item fails precisely."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bridge_helpers import RELEASE, free_port
from mavlink_bridge.fleet import Fleet, FleetError, parse_connect
from mavlink_bridge.mission import build_missions
from mavlink_bridge.protocol import MissionUploadError, compare_items, upload_verified
from mavlink_bridge.wire import MissionItem, f32, mavlink
from peer import ITEM_FIELDS, Faults
from salvo.ardupilot_mission import stored_altitude_m, stored_item, stored_mission

SITL = Path(__file__).resolve().parents[1] / "data" / "arduplane_sitl" / "runA_readback.json"
WP, TURNS = mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TURNS


def _item(d: dict) -> MissionItem:
    return MissionItem(seq=d["seq"], frame=d["frame"], command=d["command"],
                       autocontinue=d["autocontinue"], param1=d["p1"], param2=d["p2"],
                       param3=d["p3"], param4=d["p4"], x=d["x"], y=d["y"], z=d["z"])


def _sitl():
    doc = json.loads(SITL.read_text())
    return {aid: (tuple(map(_item, v["sent"])), tuple(map(_item, v["readback"])))
            for aid, v in doc.items()}


def _stored_values(values: tuple) -> tuple:
    """Peer hook: keep an item as ArduPlane does (home included: ArduPilot would keep its
    own, here the uploaded one, normalised)."""
    item = stored_item(MissionItem(**dict(zip(ITEM_FIELDS, values, strict=True))))
    return tuple(getattr(item, f) for f in ITEM_FIELDS)


@pytest.fixture(scope="module")
def mission(plan):
    m = build_missions(plan, release_utc=RELEASE)["A2"]
    assert any(i.command == TURNS for i in m.items)
    return m


# ----------------------------------------------------------------- the model vs ArduPlane
def test_model_reproduces_the_arduplane_sitl_read_back():
    """Every item after home, as ArduPlane SITL 4.7.0-dev sent it back, is the model's stored
    form of the item sent (all fields, float32 exact); the read-back is not the items sent."""
    n = changed = 0
    for aid, (sent, back) in _sitl().items():
        assert len(sent) == len(back), aid
        for a, b in zip(sent[1:], back[1:], strict=True):
            assert stored_item(a).differences(b, ignore=("current",)) == [], (aid, a.seq)
            changed += bool(a.differences(b, ignore=("current",)))
            n += 1
    assert n == 198 and changed == n  # every one came back different from what was sent


def test_sitl_read_back_passes_for_ardupilot_and_fails_verbatim():
    for aid, (sent, back) in _sitl().items():
        compare_items(sent, back, aircraft_id=aid, has_home=True, dialect="ardupilot")
        with pytest.raises(MissionUploadError, match=rf"^{aid}: item 1: mismatch: read back "
                                                     r"differs: frame: sent 2, generic stores "
                                                     r"2, received 0$"):
            compare_items(sent, back, aircraft_id=aid, has_home=True, dialect="generic")


# ----------------------------------------------------------------- over a socket
def _connect(gcs, peers, **kw):
    vehicle = peers(gcs.local_port, **kw)
    return vehicle, gcs.wait_vehicle(sysid=vehicle.sysid, timeout_s=5.0)


def test_upload_verified_against_a_vehicle_storing_as_arduplane(gcs, peers, mission):
    vehicle, ch = _connect(gcs, peers, faults=Faults(store_as=_stored_values))
    upload_verified(ch, mission.items, aircraft_id="A2", has_home=True, dialect="ardupilot")
    kept = [tuple(getattr(i, f) for f in ITEM_FIELDS) for i in stored_mission(mission.items)]
    assert vehicle.items == kept
    assert vehicle.items != [tuple(getattr(i, f) for f in ITEM_FIELDS) for i in mission.items]
    with pytest.raises(MissionUploadError, match=r"^A2: item 1: mismatch: .*frame: sent 2, "
                                                 r"generic stores 2, received 0$"):
        upload_verified(ch, mission.items, aircraft_id="A2", has_home=True, dialect="generic")


def test_fleet_upload_checks_each_mission_against_its_dialect(plan):
    from peer import ScriptedVehicle

    missions = build_missions(plan, release_utc=RELEASE)
    ports = {aid: free_port() for aid in missions}
    vehicles = [ScriptedVehicle(p, sysid=k + 1, faults=Faults(store_as=_stored_values))
                for k, p in enumerate(ports.values())]
    try:
        endpoints = [parse_connect(f"{aid}=udpin:127.0.0.1:{p}") for aid, p in ports.items()]
        with Fleet(endpoints, heartbeat_timeout_s=5.0) as fleet:
            results = fleet.upload(missions)
            assert {aid: r.n_items for aid, r in results.items()} == \
                {aid: len(m.items) for aid, m in missions.items()}
            px4 = build_missions(plan, release_utc=RELEASE, dialect="px4")
            with pytest.raises(FleetError, match=r"mismatch: read back differs: frame: sent "
                                                 r"6, px4 stores 6, received 3"):
                fleet.upload(px4)
    finally:
        for v in vehicles:
            v.close()


def test_a_moved_coordinate_fails_over_the_socket(gcs, peers, mission):
    seq = next(i.seq for i in mission.items if i.command == WP and i.seq > 4)

    def shifted(values):
        values = _stored_values(values)
        if values[0] == seq:
            values = values[:9] + (values[9] + 1,) + values[10:]  # 1e-7 degree north
        return values

    _, ch = _connect(gcs, peers, faults=Faults(store_as=shifted))
    x = mission.items[seq].x
    with pytest.raises(MissionUploadError, match=rf"^A2: item {seq}: mismatch: read back "
                                                 rf"differs: x: sent {x}, ardupilot stores "
                                                 rf"{x}, received {x + 1}$"):
        upload_verified(ch, mission.items, aircraft_id="A2", has_home=True,
                        dialect="ardupilot")


# ----------------------------------------------------------------- truly different items
def _changed(items, seq, **fields):
    return tuple(replace(i, **fields) if i.seq == seq else i for i in items)


@pytest.mark.parametrize("what", ["coordinate", "altitude", "command", "count"])
def test_a_truly_different_item_fails_with_a_precise_message(mission, what):
    back = stored_mission(mission.items)
    compare_items(mission.items, back, aircraft_id="A2", has_home=True, dialect="ardupilot")
    seq = next(i.seq for i in mission.items if i.command == WP and i.seq > 4)
    b = back[seq]
    if what == "coordinate":
        bad = _changed(back, seq, y=b.y - 1)
        msg = rf"item {seq}: mismatch: read back differs: y: sent {b.y}, ardupilot stores " \
              rf"{b.y}, received {b.y - 1}$"
    elif what == "altitude":
        bad = _changed(back, seq, z=b.z + 0.01)
        msg = rf"item {seq}: mismatch: read back differs: z: sent {b.z!r}, ardupilot stores " \
              rf"{b.z!r}, received {f32(b.z + 0.01)!r}$"
    elif what == "command":
        bad = _changed(back, seq, command=TURNS)
        msg = rf"item {seq}: mismatch: read back differs: command: sent 16, ardupilot " \
              r"stores 16, received 18$"
    else:
        bad = back[:-1]
        msg = rf"mission: mismatch: vehicle holds {len(back) - 1} items, {len(back)} were sent$"
    with pytest.raises(MissionUploadError, match="^A2: " + msg) as err:
        compare_items(mission.items, bad, aircraft_id="A2", has_home=True, dialect="ardupilot")
    assert "\n" not in str(err.value)


# ----------------------------------------------------------------- quantisation edges
def _loiter(radius_m: float, turns: float = 2.0) -> MissionItem:
    return MissionItem(4, 6, TURNS, param1=turns, param2=1.0, param3=radius_m, param4=1.0,
                       x=-353625918, y=1491611125, z=130.0)


@pytest.mark.parametrize("radius, kept", [(105.4, 105.0), (-105.4, -105.0), (255.0, 255.0),
                                          (255.9, 250.0),
                                          (1054.0, 1050.0), (-2600.0, -2550.0)])
def test_loiter_radius_whole_metres_then_tens(radius, kept):
    """≤ 255 m: whole metres (truncated); above: tens of metres (truncated: 255.9 m is kept
    as 250 m), at most 2550 m."""
    item = _loiter(radius)
    assert stored_item(item).param3 == kept
    for received, ok in ((kept, True), (f32(radius), True), (kept + np.sign(kept), False),
                         (kept - np.sign(kept), False)):
        back = (replace(stored_item(item), param3=received),)
        if ok:
            compare_items((item,), back, aircraft_id="A1", has_home=False, dialect="ardupilot")
        else:
            with pytest.raises(MissionUploadError, match=r"param3: sent .*, ardupilot stores "
                                                         rf"{kept!r}, received"):
                compare_items((item,), back, aircraft_id="A1", has_home=False,
                              dialect="ardupilot")


def test_loiter_turns_fraction_and_flags():
    assert stored_item(_loiter(105.0, 0.5)).param1 == 0.5        # 128/256
    assert stored_item(_loiter(105.0, 0.3)).param1 == 76 / 256   # 0.3·256 = 76.8 → 76
    assert stored_item(_loiter(105.0, 2.7)).param1 == 2.0
    assert stored_item(_loiter(105.0, 300.0)).param1 == 255.0
    s = stored_item(_loiter(105.0))
    assert (s.param2, s.param4, s.frame) == (0.0, 1.0, 3)        # no exit flag kept


@pytest.mark.parametrize("acceptance, kept", [(0.5, 0.0), (0.99, 0.0), (1.0, 1.0),
                                              (3.7, 3.0), (400.0, 255.0)])
def test_waypoint_acceptance_whole_metres(acceptance, kept):
    item = MissionItem(2, 6, WP, param1=3.0, param2=acceptance, param4=45.0, x=1, y=2, z=30.0)
    s = stored_item(item)
    assert (s.param1, s.param2, s.param3, s.param4) == (0.0, kept, 0.0, 0.0)
    if kept != f32(acceptance):
        with pytest.raises(MissionUploadError, match=rf"item 2: mismatch: read back differs: "
                                                     rf"param2: sent {f32(acceptance)!r}, "
                                                     rf"ardupilot stores {kept!r}, received "
                                                     rf"1.5$"):
            compare_items((item,), (replace(s, param2=1.5),), aircraft_id="A1",
                          has_home=False, dialect="ardupilot")


@pytest.mark.parametrize("z, kept_cm", [(30.48, 3048), (12.345, 1234), (91.44, 9144),
                                        (-5.555, -555), (0.004, 0)])
def test_altitude_whole_centimetres_of_float32(z, kept_cm):
    assert stored_altitude_m(z) == f32(np.float32(kept_cm) * np.float32(0.01))


def test_nav_delay_and_speed_fields():
    d = stored_item(MissionItem(1, 2, mavlink.MAV_CMD_NAV_DELAY, param1=-1, param2=9.9,
                                param3=-1, param4=52.25))
    assert (d.frame, d.param1, d.param2, d.param3, d.param4) == (0, -1.0, 9.0, 255.0, 52.0)
    s = stored_item(MissionItem(3, 2, mavlink.MAV_CMD_DO_CHANGE_SPEED, param1=1,
                                param2=15.841345, param3=-1, param4=7, x=5, z=3.0))
    assert (s.frame, s.param1, s.param2, s.param3, s.param4, s.x, s.z) == \
        (0, 1.0, f32(15.841345), -1.0, 0.0, 0, 0.0)
    j = stored_item(MissionItem(9, 2, mavlink.MAV_CMD_DO_JUMP, param1=2.9, param2=-1))
    assert (j.param1, j.param2) == (2.0, -1.0)


def test_unmodelled_commands_compare_exactly():
    item = MissionItem(5, 2, mavlink.MAV_CMD_DO_SET_SERVO, param1=9, param2=1500)
    assert stored_item(item) is item
    with pytest.raises(MissionUploadError, match=re.escape("param2: sent 1500.0, ardupilot "
                                                           "stores 1500.0, received 1501.0")):
        compare_items((item,), (replace(item, param2=1501),), aircraft_id="A1",
                      has_home=False, dialect="ardupilot")


@pytest.mark.parametrize("planned, chosen", [(11.6, 12.0), (105.4, 105.0), (254.7, 255.0),
                                             (256.0, 260.0), (304.0, 300.0), (1054.0, 1050.0)])
def test_loiter_radius_is_one_arduplane_keeps(planned, chosen):
    """The mission builder picks the nearest radius ArduPlane stores exactly (above 255 m a
    whole-metre radius would be cut to tens: 304 m flown as 300 m, off the planned timing)."""
    from types import SimpleNamespace

    from mavlink_bridge.mission import _whole_metre_orbit

    turns, v = 2, 20.0
    a = SimpleNamespace(id="A1", orbit=SimpleNamespace(radius_m=planned, count=turns,
                                                       time_s=turns * 2 * np.pi * planned / v))
    plan = SimpleNamespace(limits=SimpleNamespace(v_min_m_s=5.0, v_max_m_s=40.0))
    radius, speed = _whole_metre_orbit(plan, a)
    assert radius == chosen
    item = _loiter(radius)
    assert stored_item(item).param3 == radius
    assert turns * 2 * np.pi * radius / speed == pytest.approx(a.orbit.time_s)
