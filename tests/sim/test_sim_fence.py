"""The simulator's geofence: ArduPlane-like storage (validated as a whole, storage counted as
AC_PolyFence_loader does) and breach handling (FENCE_ENABLE, FENCE_TYPE, FENCE_ACTION → RTL,
STATUSTEXT, FENCE_STATUS, SYS_STATUS geofence bits)."""

from __future__ import annotations

import math

import numpy as np
from shapely.geometry import Point, box

from salvo.geodesy import deg_e7, enu_to_geodetic
from salvo.missionitem import MissionItem
from salvo.missionitem import mavlink as M
from sim import fence as simfence
from sim.autopilot import Mode
from sim_helpers import home_item, quiet_world, wait_for, waypoint

ACCEPTED = M.MAV_RESULT_ACCEPTED
EXCL = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
INCL = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
#: an exclusion square across A1's way east (start (18.3, 18.3) m heading east) [m]
BOX = (100.0, -40.0, 160.0, 80.0)


def polygon_items(sc, corners, command, first_seq=0):
    out = []
    for k, (e, n) in enumerate(corners):
        lat, lon, _ = enu_to_geodetic(sc.origin, e, n)
        out.append(MissionItem(first_seq + k, M.MAV_FRAME_GLOBAL, command, autocontinue=0,
                               param1=float(len(corners)), x=deg_e7(lat), y=deg_e7(lon),
                               mission_type=M.MAV_MISSION_TYPE_FENCE))
    return out


def box_corners(b):
    x0, y0, x1, y1 = b
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def fly_east(scenario, *, enable: bool, action: float = 1.0, seconds: float = 40.0):
    """A1 on a mission due east through BOX, with the box stored as an exclusion fence."""
    world = quiet_world(scenario, seed=11, vehicles=1, hold=False)
    ap = world.vehicles[0].autopilot
    fence = polygon_items(scenario, box_corners(BOX), EXCL)
    assert ap.commit_mission(M.MAV_MISSION_TYPE_FENCE, tuple(fence)) == M.MAV_MISSION_ACCEPTED
    assert ap.params.set("FENCE_ACTION", action) is None
    if enable:
        assert ap.params.set("FENCE_ENABLE", 1.0) is None
    ap.commit_mission(0, (home_item(), waypoint(scenario, 1, 400.0, 18.3)))
    world.run_for(2.0)
    assert ap.arm(True, force=False)[0] == ACCEPTED
    assert ap.set_mode(int(Mode.AUTO))[0] == ACCEPTED
    events = []
    inner = ap.step

    def step(t, dt, nav, airspeed, rate):
        n = len(ap.events)
        out = inner(t, dt, nav, airspeed, rate)
        events.extend((t, e) for e in ap.events[n:])
        return out

    ap.step = step
    world.run_for(seconds)
    return world, ap, events


def test_a_vehicle_straying_into_an_exclusion_zone_is_caught_and_returns(scenario):
    world, ap, events = fly_east(scenario, enable=True)
    log = world.truth_log(0)
    zone = box(*BOX)
    inside = np.array([zone.contains(Point(x, y)) for x, y in zip(log.x_m, log.y_m, strict=True)])
    t_in = float(log.t_s[np.argmax(inside)])
    breaches = [t for t, e in events if e == ("text", 5, "Polygon fence breached")]
    assert len(breaches) == 1
    # checked at 10 Hz: caught within one check period (plus a physics step) of entering
    assert 0.0 <= breaches[0] - t_in <= simfence.CHECK_PERIOD_S + 0.05
    assert ap.mode == Mode.RTL and ap.fence.state.count == 1
    # it turned back within about a turn diameter, and left the zone again
    assert log.x_m.max() < BOX[0] + 2 * ap.params.min_turn_radius()
    assert not inside[-200:].any()
    cleared = [t for t, e in events if e == ("fence",)]
    assert len(cleared) == 2 and cleared[0] == breaches[0]  # the breach, then its end
    assert not ap.fence.state.breached


def test_disabled_or_report_only_fence_does_not_change_the_flight(scenario):
    world, ap, events = fly_east(scenario, enable=False, seconds=20.0)
    assert world.truth_log(0).x_m.max() > BOX[2] and ap.mode == Mode.AUTO
    assert ap.fence.state.count == 0 and not any(e[0] == "fence" for _, e in events)
    world, ap, events = fly_east(scenario, enable=True, action=0.0, seconds=20.0)
    assert world.truth_log(0).x_m.max() > BOX[2] and ap.mode == Mode.AUTO
    assert ap.fence.state.count == 1  # reported (STATUSTEXT, FENCE_STATUS), no action
    assert any(e == ("text", 5, "Polygon fence breached") for _, e in events)


def test_outside_the_inclusion_zone_is_a_breach_and_fence_type_gates_it(scenario):
    world = quiet_world(scenario, seed=11, vehicles=1)
    ap = world.vehicles[0].autopilot
    inc = polygon_items(scenario, box_corners((0.0, 0.0, 40.0, 40.0)), INCL)
    assert ap.commit_mission(M.MAV_MISSION_TYPE_FENCE, tuple(inc)) == M.MAV_MISSION_ACCEPTED
    assert ap.params.set("FENCE_TYPE", 1.0) is None  # max altitude only: polygons unchecked
    assert ap.fence_enable(1.0)[0] == ACCEPTED
    assert not ap.fence.active
    assert ap.params.set("FENCE_TYPE", 4.0) is None
    assert ap.fence.active
    world.run_for(8.0)  # loitering wide of the 40 m square
    assert ap.fence.state.count >= 1
    assert ap.fence_enable(0.0)[0] == ACCEPTED and not ap.fence.state.breached


def test_storage_and_validation_follow_ac_polyfence_loader(scenario):
    sc = scenario
    ring = [(10.0 * math.cos(a), 10.0 * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 80,
                                                                          endpoint=False)]
    big = polygon_items(sc, ring, EXCL)  # 4 + 2 + 8 * 80 = 646 bytes: fits 672
    assert simfence.storage_required(big) == 646
    assert simfence.validate(big) is None
    second = polygon_items(sc, box_corners(BOX), EXCL, first_seq=80)  # + 34 = 680 > 672
    assert simfence.validate(big + second) == "Fence exceeds storage size"
    assert simfence.validate(big + second, storage_bytes=680) is None
    bad_count = polygon_items(sc, box_corners(BOX), EXCL)
    bad_count[2] = MissionItem(2, M.MAV_FRAME_GLOBAL, EXCL, param1=5.0, x=bad_count[2].x,
                               y=bad_count[2].y, mission_type=1)
    assert simfence.validate(bad_count).startswith("Unexpected vertex count")
    assert simfence.validate(polygon_items(sc, box_corners(BOX)[:2], EXCL)) \
        == "Invalid vertex count (2)"
    assert simfence.validate(polygon_items(sc, box_corners(BOX), EXCL)[:3]) \
        == "Incorrect item count"


def test_refused_fence_upload_keeps_the_old_one_over_mavlink(scenario):
    from sim.world import World
    from sim_helpers import Gcs, free_base_port

    base = free_base_port(1)
    world = World.from_scenario(scenario, seed=2, speedup=5.0, base_port=base, vehicles=1,
                                autopilot="ideal")
    gcs = Gcs(base)
    world.start()
    try:
        gcs.heartbeat()
        good = polygon_items(scenario, box_corners(BOX), EXCL)
        assert gcs.upload(good, mission_type=1) == M.MAV_MISSION_ACCEPTED
        ring = [(200 + 10 * math.cos(a), 200 + 10 * math.sin(a))
                for a in np.linspace(0, 2 * math.pi, 90, endpoint=False)]
        assert gcs.upload(polygon_items(scenario, ring, EXCL), mission_type=1) \
            == M.MAV_MISSION_ERROR
        gcs.recv("STATUSTEXT", cond=lambda m: m.text == "Fence exceeds storage size")
        assert gcs.download(mission_type=1) == good
        assert gcs.command(M.MAV_CMD_DO_FENCE_ENABLE, 1) == ACCEPTED
        st = gcs.recv("SYS_STATUS", cond=lambda m: m.onboard_control_sensors_enabled
                      & M.MAV_SYS_STATUS_GEOFENCE)
        assert st.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
        assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_FENCE_STATUS) == ACCEPTED
        fs = gcs.recv("FENCE_STATUS")
        assert (fs.breach_status, fs.breach_count) == (0, 0)
        wait_for(lambda: world.sim_time > 1.0, 10, "sim time")
    finally:
        world.stop()
        gcs.close()


def test_reposition_into_an_exclusion_zone_is_denied_while_the_fence_is_enabled(scenario):
    """AC_Fence::check_destination_within_fence: an ArduPlane with its polygon fence enabled
    denies a DO_REPOSITION destination inside an exclusion zone and keeps its target."""
    world = quiet_world(scenario, seed=11, vehicles=1, hold=False, autopilot="arduplane")
    ap = world.vehicles[0].autopilot
    fence = polygon_items(scenario, box_corners(BOX), EXCL)
    assert ap.commit_mission(M.MAV_MISSION_TYPE_FENCE, tuple(fence)) == M.MAV_MISSION_ACCEPTED
    ap.arm(True, force=False)
    inside, outside = (130.0, 20.0), (300.0, 20.0)
    kw = dict(radius_m=0.0, ccw=False, change_mode=True)
    assert ap.reposition(*inside, 100.0, **kw)[0] == ACCEPTED  # fence not enabled yet
    assert ap.params.set("FENCE_ENABLE", 1.0) is None
    assert ap.reposition(*outside, 100.0, **kw)[0] == ACCEPTED
    result, text = ap.reposition(*inside, 100.0, **kw)
    assert result == M.MAV_RESULT_DENIED and "fence" in text
    assert (ap._guided.x, ap._guided.y) == outside
