"""Link behaviour over real UDP that the conformance tests do not pin down: heartbeat flags and
rate, SYS_STATUS health, stream intervals, broadcast targets, speed commands, mission clears and
types, wall-clock protocol timeouts, MAVLink 2 framing, GUIDED setpoints and their timeout."""

from __future__ import annotations

import math
import socket
import time
from dataclasses import replace

import numpy as np
import pytest

from salvo.ardupilot_mission import stored_mission
from salvo.geodesy import deg_e7, enu_to_geodetic
from salvo.missionitem import MissionItem, mission_item_message
from salvo.missionitem import mavlink as M
from sim import autopilot as simap
from sim import link as simlink
from sim.world import WindSpec, World
from sim_helpers import Gcs, fit_circle, free_base_port, home_item, wait_for, waypoint

A = M.MAV_RESULT_ACCEPTED
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
#: SET_POSITION_TARGET_* type_mask using position only (velocity, accel, yaw, yaw rate ignored).
POSITION_ONLY = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
GUIDED = 15


@pytest.fixture
def rig(scenario):
    """open(speedup, converge, **World options) → (world, gcs): one vehicle, ground station bound
    first."""
    opened = []

    def open_(speedup: float = 10.0, converge: bool = True, **kw):
        base = free_base_port(1)
        world = World.from_scenario(scenario, seed=2, speedup=speedup, base_port=base,
                                    vehicles=1, **kw, autopilot="ideal")
        gcs = Gcs(base)
        opened.append((world, gcs))
        world.start()
        if converge:
            wait_for(lambda: world.vehicles[0].estimator.converged, 10, "estimator convergence")
            gcs.heartbeat()
        return world, gcs

    yield open_
    for world, gcs in opened:
        world.stop()
        gcs.close()


def wait_sim(world, t: float, what: str = "sim time") -> None:
    wait_for(lambda: world.sim_time >= t, 30, what, seen=lambda: world.sim_time, want=f">= {t}")


def collect(gcs, kinds, sim_s: float, clock: str = "GLOBAL_POSITION_INT"):
    """Messages of `kinds` received from now on, each with the sim time [s] of the latest
    `clock` message before it (None before the first), until that clock has advanced sim_s;
    (start of the clock, messages)."""
    out, t0, now = [], None, None
    while True:
        m = gcs.recv(list(kinds) + [clock], 5.0)
        if m.get_type() == clock:
            now = m.time_boot_ms * 1e-3
            t0 = now if t0 is None else t0
            if now - t0 >= sim_s:
                return t0, out
        if m.get_type() in kinds:
            out.append((now, m))


def in_window(msgs, t0: float, width: float) -> int:
    return sum(1 for t, _ in msgs if t is not None and t0 <= t < t0 + width - 1e-6)


def orbit(world, t_from: float, t_to: float) -> tuple[float, float, float]:
    """Circle fitted to the truth track between two sim times (waits for t_to)."""
    wait_sim(world, t_to)
    log = world.truth_log(0)
    keep = (log.t_s >= t_from) & (log.t_s <= t_to)
    return fit_circle(log.x_m[keep], log.y_m[keep])


def geo(sc, east: float, north: float) -> tuple[int, int]:
    lat, lon, _ = enu_to_geodetic(sc.origin, east, north, 0.0)
    return deg_e7(lat), deg_e7(lon)


def no_current(items):
    return [replace(i, current=0) for i in items]


# ----------------------------------------------------------------- heartbeat, health, streams
def test_heartbeat_armed_flag_custom_mode_and_rate(rig):
    world, gcs = rig(speedup=10.0)
    hb = gcs.heartbeat()
    assert hb.base_mode & CUSTOM and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_STANDBY
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A
    hb = gcs.heartbeat()
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.base_mode & CUSTOM
    assert hb.custom_mode == 12 and hb.system_status == M.MAV_STATE_ACTIVE
    # 1 Hz of sim time: counted against ATTITUDE's time_boot_ms over 6 sim seconds
    t0, msgs = collect(gcs, ["HEARTBEAT"], 6.5, clock="ATTITUDE")
    assert 5 <= in_window(msgs, t0, 6.0) <= 7
    assert all(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED for _, m in msgs)


def test_sys_status_health_follows_estimator_and_gps(rig, scenario):
    # before any step there is no GPS fix: GPS (and navigation) health clear
    offline = World.from_scenario(scenario, seed=2, speedup=5.0, base_port=free_base_port(1),
                                  vehicles=1, autopilot="ideal")
    try:
        _, args = offline.links[0]._sys_status()
        present, enabled, health = args[:3]
        assert present == enabled == simlink.SENSORS
        assert not health & M.MAV_SYS_STATUS_SENSOR_GPS
        assert not health & (M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_PREARM_CHECK)
        offline.step()
        _, args = offline.links[0]._sys_status()
        assert args[2] & M.MAV_SYS_STATUS_SENSOR_GPS
        assert not args[2] & (M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_PREARM_CHECK)
    finally:
        offline.stop()
    # over the wire: the first report (estimator not converged) lacks AHRS/PREARM, later set
    world, gcs = rig(speedup=5.0, converge=False)
    first = gcs.recv("SYS_STATUS")
    assert first.onboard_control_sensors_present == simlink.SENSORS
    h = first.onboard_control_sensors_health
    assert h & M.MAV_SYS_STATUS_SENSOR_GPS and h & M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    assert not h & M.MAV_SYS_STATUS_AHRS and not h & M.MAV_SYS_STATUS_PREARM_CHECK
    later = gcs.recv("SYS_STATUS", 10.0, lambda m: m.onboard_control_sensors_health
                     & M.MAV_SYS_STATUS_AHRS)
    assert later.onboard_control_sensors_health == simlink.SENSORS
    assert world.vehicles[0].estimator.converged


def test_message_interval_and_request_message(rig):
    _, gcs = rig(speedup=10.0)
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1) == A
    _, msgs = collect(gcs, ["ATTITUDE"], 2.0)
    assert msgs == []
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 200000) == A
    t0, msgs = collect(gcs, ["ATTITUDE"], 4.5)
    assert 19 <= in_window(msgs, t0, 4.0) <= 21  # 5 per sim second
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0) == A
    t0, msgs = collect(gcs, ["ATTITUDE"], 2.5)
    assert 19 <= in_window(msgs, t0, 2.0) <= 21  # back to the default 10 Hz
    # REQUEST_MESSAGE: answered exactly once, not turned into a stream
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == A
    _, msgs = collect(gcs, ["AUTOPILOT_VERSION"], 3.0)
    assert len(msgs) == 1
    caps = msgs[0][1].capabilities
    assert caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert caps & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_broadcast_target_acked_foreign_target_ignored(rig):
    world, gcs = rig(speedup=10.0)
    foreign0 = world.links[0].stats.foreign_target
    # addressed to sysid 7 (GET_HOME_POSITION), then broadcast 0/0 (REQUEST_MESSAGE): the
    # vehicle handles datagrams in order, so a reply to the first would come before the second
    gcs.mav.command_long_send(7, 1, M.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0)
    gcs.mav.command_long_send(0, 0, M.MAV_CMD_REQUEST_MESSAGE, 0,
                              M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    acks = []
    while not acks or acks[-1].command != M.MAV_CMD_REQUEST_MESSAGE:
        acks.append(gcs.recv("COMMAND_ACK"))
    assert [a.command for a in acks] == [M.MAV_CMD_REQUEST_MESSAGE]
    assert acks[0].result == A and acks[0].target_system == 255
    assert world.links[0].stats.foreign_target == foreign0 + 1


def test_change_speed_command_changes_flown_speed(rig):
    # a 2 m/s wind tells a ground-speed demand (constant ground speed around the loiter) from
    # an airspeed demand (constant airspeed, ground speed swinging by twice the wind)
    world, gcs = rig(speedup=20.0, wind=WindSpec(east_m_s=2.0))

    def speeds(sim_s):
        """(median, 10-90 % spread) of ground speed and of airspeed over sim_s."""
        _, msgs = collect(gcs, ["GLOBAL_POSITION_INT", "VFR_HUD"], sim_s, clock="SYSTEM_TIME")
        g = [math.hypot(m.vx, m.vy) / 100 for _, m in msgs if m.get_type() != "VFR_HUD"]
        a = [m.airspeed for _, m in msgs if m.get_type() == "VFR_HUD"]
        return [(float(np.median(v)), float(np.ptp(np.percentile(v, [10, 90])))) for v in (g, a)]

    (_, g_spread), (air, _) = speeds(13.0)  # cruise airspeed before the command
    assert abs(air - 9.144) < 0.2 and g_spread > 2.5
    assert gcs.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 6.0, -1) == A  # ground speed
    wait_sim(world, world.sim_time + 4.0)
    (ground, g_spread), (_, a_spread) = speeds(13.0)
    assert abs(ground - 6.0) < 0.4 and g_spread < 1.5 and a_spread > 2.5
    assert gcs.command(M.MAV_CMD_DO_CHANGE_SPEED, 0, 5.0, -1) == A  # airspeed
    wait_sim(world, world.sim_time + 4.0)
    (_, g_spread), (air, a_spread) = speeds(13.0)
    assert abs(air - 5.0) < 0.2 and a_spread < 1.0 and g_spread > 2.5


# ----------------------------------------------------------------- mission protocol
def test_single_item_upload_clears_mission_and_leaves_auto(rig, scenario):
    # The pose at the clear (how far into its left turn past the first waypoint, which the
    # clockwise LOITER circle must first reverse) sets the excursion after it, so the start
    # and the clear run at wall speed: their sim times vary by the link's latency, not by 20
    # times it (at 20× the excursion ranged 53–57 m).
    world, gcs = rig(speedup=20.0)
    world.set_speedup(1.0)
    items = [home_item(), waypoint(scenario, 1, 150, 20), waypoint(scenario, 2, 150, 150)]
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A
    assert gcs.command(M.MAV_CMD_MISSION_START, 0, 0) == A
    gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == 10)
    t_start = world.sim_time
    world.set_speedup(20.0)
    wait_sim(world, t_start + 2.5)
    world.set_speedup(1.0)
    wait_sim(world, t_start + 3.0)
    # MAVSDK's clear with ArduPilot: a mission of one dummy item (the home slot)
    dummy = MissionItem(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT)
    gcs.mav.mission_count_send(1, 1, 1, 0)
    gcs.recv("MISSION_REQUEST_INT", cond=lambda m: m.seq == 0)
    gcs.mav.send(mission_item_message(dummy, 1, 1))
    assert gcs.recv("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    world.set_speedup(20.0)
    # the commit came within 0.1 s sim before the next position report
    t_clear, told = None, False
    while t_clear is None or not told:
        m = gcs.recv(["GLOBAL_POSITION_INT", "STATUSTEXT"])
        if m.get_type() == "STATUSTEXT":
            told = told or "mission cleared in AUTO" in m.text
        elif t_clear is None:
            t_clear = m.time_boot_ms * 1e-3 - 0.05
    gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == 12)
    cur = gcs.recv("MISSION_CURRENT")
    assert cur.mission_state == M.MISSION_STATE_NO_MISSION and cur.total == 1
    kept = no_current(gcs.download())  # the home slot is all that is kept: the vehicle's home
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, 10) == M.MAV_RESULT_FAILED
    # LOITER here: the circle tangent to the pose at the clear (its capture can take a
    # minute of sim time, so the circle itself is checked), and the vehicle stays by it
    ap = world.vehicles[0].autopilot
    log = world.truth_log(0)
    px, py = np.interp(t_clear, log.t_s, log.x_m), np.interp(t_clear, log.t_s, log.y_m)
    c, r_loiter = ap._loiter, ap.params["WP_LOITER_RAD"]
    assert c.radius == r_loiter and abs(math.hypot(c.cx - px, c.cy - py) - r_loiter) < 3.0
    wait_sim(world, t_clear + 25.0)
    log = world.truth_log(0)
    after = log.t_s >= t_clear
    assert np.hypot(log.x_m[after] - c.cx, log.y_m[after] - c.cy).max() < 2 * r_loiter + 20.0
    home = gcs.recv("HOME_POSITION")
    assert [(i.command, i.frame, i.x, i.y) for i in kept] == \
        [(dummy.command, M.MAV_FRAME_GLOBAL, home.latitude, home.longitude)]


def test_fence_upload_leaves_flight_mission(rig, scenario):
    _, gcs = rig(speedup=10.0)
    items = [home_item(), waypoint(scenario, 1, 150, 20), waypoint(scenario, 2, 150, 150),
             waypoint(scenario, 3, 20, 150)]
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    corners = [(0, 0), (300, 0), (300, 300), (0, 300)]
    fence = [MissionItem(k, M.MAV_FRAME_GLOBAL_INT,
                         M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, param1=4,
                         x=geo(scenario, e, n)[0], y=geo(scenario, e, n)[1], mission_type=1)
             for k, (e, n) in enumerate(corners)]
    assert gcs.upload(fence, mission_type=1) == M.MAV_MISSION_ACCEPTED
    assert no_current(gcs.download())[1:] == list(stored_mission(items)[1:])  # as ArduPlane
    assert gcs.download(mission_type=1) == fence
    assert gcs.recv("MISSION_CURRENT").total == len(items)


def test_mission_timeouts_are_wall_clock_at_full_speed(rig, scenario):
    world, gcs = rig(speedup=10.0)
    # quiet the link first (a flat-out stream would flood the ground station), then go flat out
    for mid in simlink.DEFAULT_STREAMS:
        assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, -1) == A
    world.set_speedup(math.inf)
    items = [home_item(), waypoint(scenario, 1, 150, 20), waypoint(scenario, 2, 150, 150)]
    pause = 0.3
    assert pause < simlink.MISSION_TIMEOUT_S
    gcs.mav.mission_count_send(1, 1, len(items), 0)
    requested = []
    while True:
        m = gcs.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], 5.0)
        if m.get_type() == "MISSION_ACK":
            break
        requested.append(m.seq)
        t_sim = world.sim_time
        time.sleep(pause)
        assert world.sim_time - t_sim > 10 * simlink.MISSION_TIMEOUT_S  # many sim timeouts
        gcs.mav.send(mission_item_message(items[m.seq], 1, 1))
    assert m.type == M.MAV_MISSION_ACCEPTED
    assert requested == [0, 1, 2]  # never re-requested
    world.set_speedup(10.0)
    assert [i.x for i in gcs.download()[1:]] == [i.x for i in items[1:]]  # seq 0: home


# ----------------------------------------------------------------- framing
def test_first_datagram_is_mavlink2(scenario):
    base = free_base_port(1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", base))
    sock.settimeout(5.0)
    world = World.from_scenario(scenario, seed=2, speedup=5.0, base_port=base, vehicles=1,
                                autopilot="ideal")
    try:
        world.start()
        data, _ = sock.recvfrom(65535)
    finally:
        world.stop()
        sock.close()
    assert data[0] == 0xFD
    i, frames = 0, 0
    while i < len(data):  # every frame of it
        assert data[i] == 0xFD
        i += 12 + data[i + 1] + (13 if data[i + 2] & M.MAVLINK_IFLAG_SIGNED else 0)
        frames += 1
    assert i == len(data) and frames >= 1


# ----------------------------------------------------------------- GUIDED
def local_target(gcs, frame: int, north: float, east: float, alt: float = 30.48) -> None:
    gcs.mav.set_position_target_local_ned_send(0, 1, 1, frame, POSITION_ONLY, north, east, -alt,
                                               0, 0, 0, 0, 0, 0, 0, 0)


def global_target(gcs, sc, east: float, north: float, alt: float = 30.48) -> None:
    lat7, lon7 = geo(sc, east, north)
    gcs.mav.set_position_target_global_int_send(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                POSITION_ONLY, lat7, lon7, alt, 0, 0, 0, 0, 0,
                                                0, 0, 0)


def enter_guided(gcs, via_set_mode: bool) -> None:
    if via_set_mode:
        gcs.mav.set_mode_send(1, CUSTOM, GUIDED)
        ack = gcs.recv("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
        assert ack.result == A
    else:
        assert gcs.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED) == A
    gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == GUIDED)


@pytest.mark.parametrize("frame", ["global", "local", "offset"])
def test_guided_position_setpoint_flies_there_and_circles(rig, scenario, frame):
    world, gcs = rig(speedup=20.0)
    ap = world.vehicles[0].autopilot
    enter_guided(gcs, via_set_mode=frame == "global")
    east, north = 140.0, 110.0  # ~150 m from the start pose, east ≠ north
    if frame == "global":
        global_target(gcs, scenario, east, north)
    elif frame == "local":
        local_target(gcs, M.MAV_FRAME_LOCAL_NED, north, east)
    else:
        pos = gcs.recv("LOCAL_POSITION_NED")  # x north, y east
        de, dn = 120.0, -60.0
        east, north = pos.y + de, pos.x + dn
        local_target(gcs, M.MAV_FRAME_LOCAL_OFFSET_NED, dn, de)
    g = wait_for(lambda: ap._guided, 5, "the setpoint")
    t_sent = world.sim_time
    assert math.hypot(g.x - east, g.y - north) < (4.0 if frame == "offset" else 0.5)
    assert abs(g.alt - 30.48) < 0.01 and math.isnan(g.vx)
    cx, cy, r = orbit(world, t_sent + 50.0, t_sent + 63.0)  # captured by then
    assert math.hypot(cx - g.x, cy - g.y) < 3.0
    assert abs(r - ap.params["WP_LOITER_RAD"]) < 3.0


def test_guided_local_frame_outside_1_and_7_is_refused(rig):
    world, gcs = rig(speedup=10.0)
    enter_guided(gcs, via_set_mode=False)
    local_target(gcs, M.MAV_FRAME_BODY_OFFSET_NED, 50.0, 50.0)
    gcs.recv("STATUSTEXT", cond=lambda m: "unsupported" in m.text)
    assert world.vehicles[0].autopilot._guided is None


def test_guided_timeout_loiters_on_last_setpoint(rig, scenario, monkeypatch):
    monkeypatch.setattr(simap, "GUIDED_TIMEOUT_S", 0.2)  # wall clock; 4 sim s at 20x
    world, gcs = rig(speedup=20.0)
    ap = world.vehicles[0].autopilot
    enter_guided(gcs, via_set_mode=True)
    global_target(gcs, scenario, -120.0, 140.0)
    last = (170.0, -100.0)  # the last setpoint, elsewhere
    global_target(gcs, scenario, *last)
    wait_for(lambda: ap._guided is not None and abs(ap._guided.x - last[0]) < 0.5, 5,
             "the last setpoint")
    wait_for(lambda: ap._guided is None, 10, "the setpoint timeout")
    t_out = world.sim_time
    log = world.truth_log(0)
    assert math.hypot(log.x_m[-1] - last[0], log.y_m[-1] - last[1]) > 80.0  # still far from it
    gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == GUIDED)  # stays in GUIDED
    cx, cy, r = orbit(world, t_out + 50.0, t_out + 63.0)
    assert math.hypot(cx - last[0], cy - last[1]) < 3.0
    assert abs(r - ap.params["WP_LOITER_RAD"]) < 3.0


def test_wind_message_reports_the_estimate_as_arduplane(rig):
    # WIND (ardupilotmega 168) at 1 Hz by default: the compass direction the wind blows
    # *from* and its speed; 3 m/s towards the north-east blows from 225°
    world, gcs = rig(speedup=20.0, wind=WindSpec(east_m_s=3.0 / math.sqrt(2),
                                                 north_m_s=3.0 / math.sqrt(2)))
    assert M.MAVLINK_MSG_ID_WIND in simlink.DEFAULT_STREAMS
    wait_sim(world, world.sim_time + 30.0)  # the estimator learns the wind in flight
    _, msgs = collect(gcs, ["WIND"], 5.0, clock="SYSTEM_TIME")
    msg = msgs[-1][1]
    assert abs(msg.speed - 3.0) < 0.6 and msg.speed_z == 0.0
    assert abs(math.remainder(math.radians(msg.direction - 225.0), 2 * math.pi)) < 0.2
