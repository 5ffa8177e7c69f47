"""MAVLink conformance of a simulated vehicle, driven by pymavlink over real UDP sockets."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
from dataclasses import replace

import pytest

from salvo.ardupilot_mission import stored_mission
from salvo.missionitem import MissionItem
from salvo.missionitem import mavlink as M
from sim import link_mission
from sim.world import World
from sim_helpers import Gcs, free_base_port, home_item, speed_item, wait_for, waypoint

A = M.MAV_RESULT_ACCEPTED


def mission(sc):
    return [home_item(), speed_item(1, 7.5), waypoint(sc, 2, 150, 20, radius=4.0),
            waypoint(sc, 3, 150, 150, radius=3.5),
            waypoint(sc, 4, 60, 150, command=M.MAV_CMD_NAV_LOITER_TURNS, p1=1, p3=-20.0),
            MissionItem(5, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_JUMP, param1=2, param2=1)]


def test_identity_streams_and_mavlink2(rig):
    world, gcs = rig
    hb = gcs.heartbeat()
    assert hb.type == M.MAV_TYPE_FIXED_WING and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.get_srcComponent() == 1 and hb.custom_mode == 12
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 framing
    for kind in ("SYS_STATUS", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE",
                 "VFR_HUD", "GPS_RAW_INT", "HOME_POSITION", "EXTENDED_SYS_STATE",
                 "SYSTEM_TIME", "MISSION_CURRENT"):
        gcs.recv(kind)
    st = gcs.recv("SYS_STATUS", cond=lambda m: m.onboard_control_sensors_health
                  & M.MAV_SYS_STATUS_AHRS)
    assert st.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_GPS
    gpi = gcs.recv("GLOBAL_POSITION_INT")
    assert abs(gpi.relative_alt - 30480) < 500
    st_time = gcs.recv("SYSTEM_TIME")
    assert abs(st_time.time_unix_usec / 1e6 - (world.epoch_utc_s + st_time.time_boot_ms / 1e3)) \
        < 0.01


def test_mission_read_back_is_what_arduplane_stores(rig, scenario):
    """Over the socket the vehicle sends back the model's stored form of every item (frames
    0/3, whole-metre radii, no yaw, altitude in whole cm, float32 bit for bit) and its own
    home (HOME_POSITION) as seq 0 — not the items as sent."""
    _, gcs = rig
    items = mission(scenario)
    items[2] = replace(items[2], param3=math.nan, param4=math.nan)  # MAVSDK-style NaNs
    items[3] = replace(items[3], param4=271.5, z=30.48)  # yaw: not kept; 30.48 m: 3048 cm
    items[4] = replace(items[4], param1=2.7, param2=1.0, param3=-105.4)
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    got = gcs.download()
    home = gcs.recv("HOME_POSITION")
    want = stored_mission(items, home=(home.latitude, home.longitude, home.altitude / 1e3))
    assert len(got) == len(items)
    assert (got[0].x, got[0].y, got[0].frame) == (home.latitude, home.longitude, 0)
    assert got[0].z == pytest.approx(home.altitude / 1e3, abs=0.01)
    assert [g.frame for g in got[1:]] == [0, 3, 3, 3, 0]  # sent 2, 6, 6, 6, 2
    assert (got[3].param4, got[4].param1, got[4].param2, got[4].param3) == (0.0, 2.0, 0.0,
                                                                            -105.0)
    assert got[2].param2 == 4.0 and got[3].param2 == 3.0  # acceptance 4.0 / 3.5 → whole m
    for a, b in zip(want, got, strict=True):
        for f in ("seq", "frame", "command", "autocontinue", "x", "y", "mission_type"):
            assert getattr(a, f) == getattr(b, f), (a.seq, f)
        for f in ("param1", "param2", "param3", "param4", "z"):
            assert struct.pack("<f", getattr(a, f)) == struct.pack("<f", getattr(b, f)), \
                (a.seq, f)
    # fence type kept apart
    assert gcs.download(mission_type=1) == []


def test_partial_write_clear_and_rejections(rig, scenario):
    world, gcs = rig
    items = mission(scenario)
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    new3 = waypoint(scenario, 3, 100, 100, radius=6.0)
    gcs.mav.mission_write_partial_list_send(1, 1, 3, 3, 0)
    req = gcs.recv("MISSION_REQUEST_INT")
    assert req.seq == 3
    from salvo.missionitem import mission_item_message
    gcs.mav.send(mission_item_message(new3, 1, 1))
    assert gcs.recv("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    got = gcs.download()
    assert got[3].x == new3.x and got[3].param2 == 6.0 and got[2].x == items[2].x
    # bad partial range
    gcs.mav.mission_write_partial_list_send(1, 1, 9, 12, 0)
    assert gcs.recv("MISSION_ACK").type == M.MAV_MISSION_ERROR
    # out-of-range latitude rejects the upload and keeps the old mission
    bad = mission(scenario)
    bad[2] = replace(bad[2], x=950_000_000)
    assert gcs.upload(bad) == M.MAV_MISSION_INVALID_PARAM5_X
    assert gcs.download()[3].x == new3.x
    # absurd count
    gcs.mav.mission_count_send(1, 1, 65535, 0)
    assert gcs.recv("MISSION_ACK").type == M.MAV_MISSION_NO_SPACE
    gcs.mav.mission_clear_all_send(1, 1, 0)
    assert gcs.recv("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert gcs.download() == []
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 10) == M.MAV_RESULT_FAILED


def test_interrupted_upload_keeps_old_mission(rig, scenario, monkeypatch):
    world, gcs = rig
    monkeypatch.setattr(link_mission, "MISSION_TIMEOUT_S", 0.05)  # where the protocol reads it
    items = mission(scenario)
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    gcs.mav.mission_count_send(1, 1, 4, 0)
    from salvo.missionitem import mission_item_message
    gcs.recv("MISSION_REQUEST_INT", cond=lambda m: m.seq == 0)
    gcs.mav.send(mission_item_message(home_item(), 1, 1))
    gcs.recv("MISSION_REQUEST_INT", cond=lambda m: m.seq == 1)
    # the ground station goes silent: re-requests, then the vehicle cancels
    ack = gcs.recv("MISSION_ACK", timeout=5.0)
    assert ack.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert [i.x for i in gcs.download()[1:]] == [i.x for i in items[1:]]


def test_every_command_acked(rig, scenario):
    world, gcs = rig
    C = M
    wait_for(lambda: world.vehicles[0].estimator.converged, 10, "estimator convergence")
    assert gcs.command(C.MAV_CMD_DO_SET_MODE, 1, 10) == C.MAV_RESULT_FAILED  # empty mission
    assert gcs.command(C.MAV_CMD_MISSION_START) == C.MAV_RESULT_FAILED
    assert gcs.upload(mission(scenario)) == C.MAV_MISSION_ACCEPTED
    assert gcs.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A
    assert gcs.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 7) == C.MAV_RESULT_DENIED
    assert gcs.command(C.MAV_CMD_DO_SET_MODE, 129, 10) == A
    assert gcs.command(C.MAV_CMD_DO_SET_MODE, 0, 10) == C.MAV_RESULT_DENIED
    assert gcs.command(C.MAV_CMD_DO_SET_MODE, 1, 99) == C.MAV_RESULT_FAILED
    assert gcs.command(C.MAV_CMD_MISSION_START, 0, 0) == A
    assert gcs.command(C.MAV_CMD_DO_CHANGE_SPEED, 1, 8.0, -1) == A
    assert gcs.command(C.MAV_CMD_DO_CHANGE_SPEED, 0, 40.0, -1) == C.MAV_RESULT_DENIED
    assert gcs.command(C.MAV_CMD_DO_SET_MISSION_CURRENT, 3) == A
    assert gcs.recv("MISSION_CURRENT", cond=lambda m: m.seq == 3)
    assert gcs.command(C.MAV_CMD_DO_SET_MISSION_CURRENT, 42) == C.MAV_RESULT_DENIED
    gcs.mav.mission_set_current_send(1, 1, 2)
    gcs.recv("MISSION_CURRENT", cond=lambda m: m.seq == 2)
    assert gcs.command(C.MAV_CMD_REQUEST_MESSAGE, C.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == A
    ver = gcs.recv("AUTOPILOT_VERSION")
    assert ver.capabilities & C.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert ver.capabilities & C.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert gcs.command(C.MAV_CMD_REQUEST_MESSAGE, 9999) == C.MAV_RESULT_DENIED
    assert gcs.command(C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == A
    assert gcs.command(C.MAV_CMD_GET_HOME_POSITION) == A
    assert gcs.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_ATTITUDE, -1) == A
    assert gcs.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e5) == C.MAV_RESULT_DENIED
    assert gcs.command(C.MAV_CMD_NAV_LAND) == C.MAV_RESULT_UNSUPPORTED
    gcs.mav.set_mode_send(1, 1, 12)
    assert gcs.recv("COMMAND_ACK", cond=lambda m: m.command == C.MAV_CMD_DO_SET_MODE).result == A
    gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == 12)
    assert gcs.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 0) == A
    gcs.recv("HEARTBEAT", cond=lambda m: not m.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED)


def test_arming_refused_before_estimator_converges(scenario):
    base = free_base_port(1)
    world = World.from_scenario(scenario, seed=2, speedup=1.0, base_port=base, vehicles=1,
                                autopilot="ideal")
    gcs = Gcs(base)
    try:
        world.start()
        gcs.heartbeat()
        assert not world.vehicles[0].estimator.converged
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
        gcs.recv("STATUSTEXT", cond=lambda m: "PreArm" in m.text)
    finally:
        world.stop()
        gcs.close()


def test_parameters_and_ftp_nak(rig):
    world, gcs = rig
    gcs.mav.param_request_list_send(1, 1)
    first = gcs.recv("PARAM_VALUE")
    names = {first.param_id}
    for _ in range(first.param_count - 1):
        names.add(gcs.recv("PARAM_VALUE").param_id)
    assert {"WP_RADIUS", "WP_LOITER_RAD", "AIRSPEED_CRUISE", "AIRSPEED_MAX"} <= names
    gcs.mav.param_set_send(1, 1, b"WP_LOITER_RAD", 30.0, M.MAV_PARAM_TYPE_REAL32)
    assert gcs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "WP_LOITER_RAD").param_value \
        == 30.0
    assert world.vehicles[0].autopilot.params["WP_LOITER_RAD"] == 30.0
    gcs.mav.param_set_send(1, 1, b"WP_LOITER_RAD", 3.0, M.MAV_PARAM_TYPE_REAL32)
    assert gcs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "WP_LOITER_RAD").param_value \
        == 30.0
    gcs.recv("STATUSTEXT", cond=lambda m: "WP_LOITER_RAD" in m.text)
    gcs.mav.param_request_read_send(1, 1, b"WP_RADIUS", -1)
    assert gcs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "WP_RADIUS").param_value == 5.0
    payload = list(struct.pack("<HBBBBBBI", 7, 0, 4, 15, 0, 0, 0, 0) + b"@PARAM/param.pck")
    gcs.mav.file_transfer_protocol_send(0, 1, 1, payload + [0] * (251 - len(payload)))
    nak = gcs.recv("FILE_TRANSFER_PROTOCOL")
    assert nak.payload[3] == 129 and nak.payload[5] == 4 and nak.payload[12] == 10


def test_malformed_and_hostile_traffic_is_counted_and_ignored(rig):
    world, gcs = rig
    link = world.links[0]
    sock = gcs.conn.port
    peer = link.sock.getsockname()
    good = M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(M.MAVLink(None, 255, 190))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(good)
    unknown[7] = 0xEE  # message id 0xEE... not in the dialect
    before = link.stats
    b = (before.bad_crc, before.unknown_id, before.truncated, before.foreign_target,
         before.rejected_value)
    sock.sendto(bytes(bad_crc), peer)
    sock.sendto(bytes(unknown[:7]) + bytes([0xEE, 0xEE, 0x00]) + bytes(unknown[10:]), peer)
    sock.sendto(good[:6], peer)
    sock.sendto(b"\x00garbage\xff" * 5, peer)
    gcs.mav.command_long_send(9, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    gcs.mav.command_long_send(1, 42, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    gcs.mav.set_position_target_global_int_send(0, 1, 1, 6, 0, 0, 0, math.nan, 0, 0, 0, 0,
                                                0, 0, 0, 0)
    gcs.mav.mission_count_send(1, 1, 65535, 0)
    gcs.recv("MISSION_ACK")
    wait_for(lambda: link.stats.rejected_value >= b[4] + 2, 5, "rejections counted",
             seen=lambda: link.stats.rejected_value, want=f">= {b[4] + 2}")
    s = link.stats
    assert s.bad_crc >= b[0] + 1
    assert s.unknown_id >= b[1] + 1
    assert s.truncated >= b[2] + 1
    assert s.foreign_target >= b[3] + 2
    assert not world.vehicles[0].autopilot.armed
    p0 = gcs.recv("LOCAL_POSITION_NED")
    p1 = gcs.recv("LOCAL_POSITION_NED", cond=lambda m: m.time_boot_ms > p0.time_boot_ms + 2000)
    assert math.hypot(p1.x - p0.x, p1.y - p0.y) > 5.0  # still flying
    sys_status = gcs.recv("SYS_STATUS")
    assert sys_status.errors_comm >= 5


def test_three_vehicles_and_listen_mode(scenario):
    base = free_base_port(3)
    world = World.from_scenario(scenario, seed=1, speedup=5.0, base_port=base, listen=True,
                                autopilot="ideal")
    from pymavlink import mavutil
    conns = [mavutil.mavlink_connection(f"udpout:127.0.0.1:{base + i}", source_system=255)
             for i in range(3)]
    try:
        world.start()
        for i, c in enumerate(conns):
            c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = c.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
            assert hb is not None and hb.get_srcSystem() == i + 1
        assert [c[2] for c in world.connection_strings()] == [
            f"udpout:127.0.0.1:{base + i}" for i in range(3)]
    finally:
        world.stop()
        for c in conns:
            c.close()


def test_tlog_readable_by_mavlogdump(rig, tmp_path):
    world, gcs = rig
    gcs.recv("GLOBAL_POSITION_INT")
    world.stop()
    tlog = tmp_path / "A1.tlog"
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types",
                          "HEARTBEAT", str(tlog)], capture_output=True, text=True, timeout=60)
    if out.returncode != 0 or "HEARTBEAT" not in out.stdout:
        tool = subprocess.run(["mavlogdump.py", "--types", "HEARTBEAT", str(tlog)],
                              capture_output=True, text=True, timeout=60)
        assert "HEARTBEAT" in tool.stdout, out.stderr + tool.stderr
