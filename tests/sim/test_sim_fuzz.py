"""Fuzzing a simulated vehicle's UDP port while it flies a mission: a seeded generator of
malformed datagrams (random bytes, truncated frames, bad CRC, single-byte corruptions, valid
frames with out-of-range fields) must not crash the vehicle, nor change its mission or flight:
the truth trajectory equals that of an unfuzzed run of the same seed (lockstep), exactly."""

from __future__ import annotations

import math
import random
import select
import socket

import pytest

from salvo.missionitem import mavlink as M
from salvo.missionitem import mission_item_message
from sim.world import World
from sim_helpers import free_base_port, home_item, speed_item, waypoint

HANDLED_COMMANDS = {M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE,
                    M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_CHANGE_SPEED,
                    M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_REQUEST_MESSAGE,
                    M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                    M.MAV_CMD_GET_HOME_POSITION}
BAD_FLOATS = (math.nan, math.inf, -math.inf, 1e30, -1e30)


def _out_of_range(rng: random.Random, n_items: int):
    """One valid MAVLink message (targeted at sysid 1) whose values are out of range."""
    bad = rng.choice(BAD_FLOATS)
    k = rng.randrange(14)
    if k == 0:
        return M.MAVLink_mission_count_message(1, 1, rng.choice([65535, 10_000, 1001]), 0)
    if k == 1:
        return M.MAVLink_mission_count_message(1, 1, rng.randrange(1, 5),
                                               rng.choice([3, 4, 99, 254, 255]))
    if k == 2:  # float item with NaN latitude or seq beyond any count
        return M.MAVLink_mission_item_message(
            1, 1, rng.choice([0, 1, n_items + 3, 65535]), M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 2, 0, 0, bad, rng.choice([bad, 149.0]), 30.0, 0)
    if k == 3:
        return M.MAVLink_mission_item_int_message(
            1, 1, rng.choice([n_items + 1, 65535]), M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            rng.randrange(65536), 0, 1, bad, bad, bad, bad, 2_000_000_000, -2_000_000_000,
            bad, rng.choice([0, 7, 200]))
    if k == 4:  # unknown command ids
        cmd = rng.randrange(65536)
        while cmd in HANDLED_COMMANDS:
            cmd = rng.randrange(65536)
        return M.MAVLink_command_long_message(1, 1, cmd, 0, *(rng.choice(BAD_FLOATS + (0.0,))
                                                               for _ in range(7)))
    if k == 5:  # arm/disarm with a param1 that is neither 0 nor 1
        return M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                              rng.choice([2.0, -1.0, bad]), bad, 0, 0, 0, 0, 0)
    if k == 6:  # set mode: not a number, or without CUSTOM_MODE_ENABLED
        return M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0,
                                              rng.choice([bad, 0.0]), rng.choice([bad, 10.0]),
                                              0, 0, 0, 0, 0)
    if k == 7:
        return M.MAVLink_mission_set_current_message(1, 1, rng.choice([n_items, 999, 65535]))
    if k == 8:
        name = rng.choice([b"NO_SUCH_PARAM", b"", b"\xff\xfe", b"NAVL1_PERIOD", b"WP_RADIUS",
                           b"SYSID_THISMAV"])
        value = rng.choice([bad, -5.0, 1e9]) if name != b"SYSID_THISMAV" else 9.0
        return M.MAVLink_param_set_message(1, 1, name, value, M.MAV_PARAM_TYPE_REAL32)
    if k == 9:
        return M.MAVLink_set_position_target_global_int_message(
            0, 1, 1, rng.choice([M.MAV_FRAME_GLOBAL_INT, 99]), 0, 2_000_000_000,
            -2_000_000_000, bad, bad, bad, bad, 0, 0, 0, 0, 0)
    if k == 10:
        return M.MAVLink_mission_request_int_message(1, 1, rng.choice([n_items, 65535]),
                                                     rng.choice([0, 1, 2, 77]))
    if k == 11:
        return M.MAVLink_mission_write_partial_list_message(1, 1, rng.choice([-5, 50, 3]),
                                                            rng.choice([-7, 40, 1]), 0)
    if k == 12:  # a command for another vehicle
        return M.MAVLink_command_long_message(rng.choice([2, 7, 254]), 1,
                                              M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0,
                                              0, 0, 0, 0)
    payload = [rng.randrange(256) for _ in range(251)]
    payload[3] = rng.choice([0, 4, 200])
    return M.MAVLink_file_transfer_protocol_message(0, 1, 1, payload)


def fuzz_datagrams(seed: int, n: int, n_items: int):
    """n malformed datagrams (bytes), reproducible from seed."""
    rng = random.Random(seed)
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)

    def frame(msg) -> bytes:
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    out = []
    for _ in range(n):
        kind = rng.randrange(7)
        if kind == 0:  # random bytes, sometimes starting like a frame
            data = bytearray(rng.randbytes(rng.randrange(1, 300)))
            if rng.random() < 0.5:
                data[0] = rng.choice([0xFD, 0xFE])
            out.append(bytes(data))
            continue
        f = frame(_out_of_range(rng, n_items))
        if kind == 1:  # truncated
            out.append(f[:rng.randrange(1, len(f))])
        elif kind == 2:  # bad CRC
            i = len(f) - rng.choice([1, 2])
            out.append(f[:i] + bytes([f[i] ^ rng.randrange(1, 256)]) + f[i + 1:])
        elif kind == 3:  # one corrupted payload/header byte (CRC-16 catches every one)
            i = rng.randrange(1, len(f) - 2)
            out.append(f[:i] + bytes([f[i] ^ rng.randrange(1, 256)]) + f[i + 1:])
        elif kind == 4:  # unknown message id, valid CRC of its own (MAVLink_unknown)
            g = bytearray(f)
            g[7:10] = rng.choice([b"\x99\x99\x00", b"\x10\x27\x00", b"\xff\xff\xff"])
            out.append(bytes(g))
        elif kind == 5:  # two frames glued with garbage between
            out.append(f + rng.randbytes(rng.randrange(1, 20)) + frame(_out_of_range(rng,
                                                                                     n_items)))
        else:  # a valid frame with out-of-range values
            out.append(f)
    return out


def mission(sc):
    return [home_item(), speed_item(1, 16.0), waypoint(sc, 2, 400, 100, radius=5.0),
            waypoint(sc, 3, 600, 600, radius=5.0), waypoint(sc, 4, 100, 500, radius=5.0),
            waypoint(sc, 5, 0, 300, command=M.MAV_CMD_NAV_LOITER_TURNS, p1=2, p3=-60.0)]


def _frame(mav, msg) -> bytes:
    buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return buf


def fly(scenario, *, fuzz: list[bytes] | None, seconds: float, chunk_s: float = 0.2):
    """Upload, arm, AUTO (injected at a fixed sim time), then fly `seconds` in lockstep chunks;
    with `fuzz`, send an equal share of the datagrams over UDP before each chunk."""
    base = free_base_port(1)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", base))  # stands in for the ground station (never read)
    world = World.from_scenario(scenario, seed=11, vehicles=1, speedup=math.inf,
                                base_port=base, epoch_utc_s=1.7e9)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        link, ap = world.links[0], world.vehicles[0].autopilot
        vehicle_addr = ("127.0.0.1", link.sock.getsockname()[1])
        g = M.MAVLink(None, srcSystem=255, srcComponent=191)
        items = mission(scenario)
        world.run_for(4.0)
        link.handle_datagram(_frame(g, M.MAVLink_mission_count_message(1, 1, len(items), 0)))
        for it in items:
            link.handle_datagram(_frame(g, mission_item_message(it, 1, 1)))
        link.handle_datagram(_frame(g, M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)))
        link.handle_datagram(_frame(g, M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 10, 0, 0, 0, 0, 0)))
        assert ap.armed and int(ap.mode) == 10 and len(ap.stored(0)) == len(items)
        stored = ap.stored(0)
        chunks = int(round(seconds / chunk_s))
        per = math.ceil(len(fuzz) / chunks) if fuzz else 0
        for c in range(chunks):
            if fuzz:
                part = fuzz[c * per:(c + 1) * per]
                for i in range(0, len(part), 50):  # keep well inside the socket buffer
                    for d in part[i:i + 50]:
                        tx.sendto(d, vehicle_addr)
                    world.poll(0.0)
                while select.select([link.sock], [], [], 0.01)[0]:
                    world.poll(0.0)
            world.run_for(chunk_s)
        assert ap.stored(0) == stored and int(ap.mode) == 10 and ap.armed
        return world.truth_log(0), link.stats, ap.current
    finally:
        world.stop()
        sink.close()
        tx.close()


def _run(scenario, n: int, seconds: float):
    fuzz = fuzz_datagrams(seed=20260707, n=n, n_items=len(mission(scenario)))
    assert len(fuzz) == n
    ref, ref_stats, ref_cur = fly(scenario, fuzz=None, seconds=seconds)
    got, stats, cur = fly(scenario, fuzz=fuzz, seconds=seconds)
    setup = ref_stats.datagrams  # the injected upload, arm and mode frames
    assert ref_stats.ignored == 0 and setup == len(mission(scenario)) + 3, ref_stats
    # every datagram arrived, was parsed, and the bad ones were counted
    assert stats.datagrams == n + setup
    assert stats.bad_crc > n // 10 and stats.truncated > n // 20 and stats.malformed > 0
    assert stats.unknown_id > 0 and stats.foreign_target > 0 and stats.rejected_value > n // 10
    # the flight is exactly that of the unfuzzed run
    assert cur == ref_cur
    for f in ("t_s", "x_m", "y_m", "heading_rad", "speed_m_s", "alt_m"):
        a, b = getattr(ref, f), getattr(got, f)
        assert a.shape == b.shape and (a == b).all(), f
    return stats


def test_fuzzed_port_leaves_mission_and_flight_unchanged(scenario):
    stats = _run(scenario, n=10_000, seconds=40.0)
    print(f"fuzz: {stats}")


@pytest.mark.slow
def test_fuzzed_port_long(scenario):
    _run(scenario, n=60_000, seconds=120.0)
