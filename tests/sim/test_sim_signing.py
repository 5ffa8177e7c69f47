"""MAVLink 2 signing on the simulated vehicle (`signing_key`), over real UDP with pymavlink."""

from __future__ import annotations

import hashlib
import time

import pytest

from salvo.missionitem import mavlink as M
from salvo.signing import SigningKeyError, load_signing_key
from sim import cli as simcli
from sim.link import _FastFrames
from sim.world import SimError, World
from sim_helpers import Gcs, free_base_port, home_item, wait_for, waypoint

KEY = hashlib.sha256(b"salvo-sim-test").digest()
OTHER = hashlib.sha256(b"not-the-key").digest()
AUTO, LOITER = 10, 12
FORCE = 21196


def signed_gcs(port: int, key: bytes | None, sysid: int) -> Gcs:
    gcs = Gcs(port, sysid=sysid)
    if key is not None:
        gcs.conn.setup_signing(key, sign_outgoing=True)
    return gcs


@pytest.fixture
def rig(scenario):
    base = free_base_port(3)
    world = World.from_scenario(scenario, seed=3, speedup=5.0, base_port=base,
                                signing_key=KEY)
    gcss = [signed_gcs(base, KEY, 1), signed_gcs(base + 1, None, 2),
            signed_gcs(base + 2, OTHER, 3)]
    world.start()
    for g in gcss[:2]:
        g.heartbeat()
    # the wrong key reads nothing the vehicle signs; it only learns where to send
    wait_for(lambda: gcss[2].conn.recv_match(blocking=True, timeout=0.1) is not None
             or gcss[2].conn.last_address is not None, 5.0, "a datagram from vehicle 3")
    yield world, gcss
    world.stop()
    for g in gcss:
        g.close()


def mission(sc):
    return [home_item(), waypoint(sc, 1, 300, 50), waypoint(sc, 2, 300, 300)]


def no_reply(gcs: Gcs, kind, seconds: float = 0.6) -> bool:
    try:
        gcs.recv(kind, seconds)
    except AssertionError:
        return True
    return False


def test_signed_client_flies(rig, scenario):
    world, (good, _, _) = rig
    hb = good.heartbeat()
    assert hb.get_signed() and hb.get_msgbuf()[2] & M.MAVLINK_IFLAG_SIGNED
    assert good.conn.mav.signing.goodsig_count > 0
    assert good.upload(mission(scenario)) == M.MAV_MISSION_ACCEPTED
    assert [it.seq for it in good.download()] == [0, 1, 2]
    assert good.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE) == M.MAV_RESULT_ACCEPTED
    assert good.command(M.MAV_CMD_DO_SET_MODE, 1, AUTO) == M.MAV_RESULT_ACCEPTED
    ap = world.vehicles[0].autopilot
    assert ap.armed and int(ap.mode) == AUTO and len(ap.mission.items) == 3
    assert world.links[0].stats.signature_rejected == 0


@pytest.mark.parametrize("which, counter", [(1, "unsigned"), (2, "bad_signature")])
def test_unsigned_and_wrong_key_refused(rig, scenario, which, counter):
    world, gcss = rig
    gcs, link, ap = gcss[which], world.links[which], world.vehicles[which].autopilot
    before = (len(ap.mission.items), int(ap.mode), ap.armed, ap.params["WP_RADIUS"])
    gcs.mav.mission_count_send(gcs.sysid, 1, 3, 0)
    assert no_reply(gcs, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"])
    gcs.mav.command_long_send(gcs.sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, FORCE,
                              0, 0, 0, 0, 0)
    gcs.mav.command_long_send(gcs.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, AUTO, 0, 0, 0, 0, 0)
    gcs.mav.param_set_send(gcs.sysid, 1, b"WP_RADIUS", 42.0, M.MAV_PARAM_TYPE_REAL32)
    gcs.mav.set_position_target_local_ned_send(0, gcs.sysid, 1, M.MAV_FRAME_LOCAL_NED,
                                               0b110111111000, 100, 100, -30, 0, 0, 0,
                                               0, 0, 0, 0, 0)
    assert no_reply(gcs, ["COMMAND_ACK", "PARAM_VALUE"])
    wait_for(lambda: getattr(link.stats, counter) >= 5, 5.0, f"{counter} counted",
             seen=lambda: getattr(link.stats, counter), want=">= 5")
    assert (len(ap.mission.items), int(ap.mode), ap.armed, ap.params["WP_RADIUS"]) == before
    assert ap._guided is None
    assert link.stats.received == 0


def test_replayed_signed_frames_refused(rig, scenario):
    world, (good, _, _) = rig
    ap, link = world.vehicles[0].autopilot, world.links[0]
    mav = good.conn.mav
    # capture two signed frames as a listener on the path would, as they are sent
    clear = M.MAVLink_mission_clear_all_message(1, 1, 0).pack(mav)
    good.conn.write(clear)
    good.recv("MISSION_ACK")
    assert good.upload(mission(scenario)) == M.MAV_MISSION_ACCEPTED
    to_auto = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, AUTO,
                                             0, 0, 0, 0, 0).pack(mav)
    good.conn.write(to_auto)
    ack = good.recv("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
    assert ack.result == M.MAV_RESULT_ACCEPTED and int(ap.mode) == AUTO
    assert good.command(M.MAV_CMD_DO_SET_MODE, 1, LOITER) == M.MAV_RESULT_ACCEPTED
    for frame in (to_auto, clear):
        good.conn.write(frame)
    wait_for(lambda: link.stats.replayed >= 2, 5.0, "replays counted",
             seen=lambda: link.stats.replayed, want=">= 2")
    time.sleep(0.2)
    assert int(ap.mode) == LOITER and len(ap.mission.items) == 3
    # the genuine stream goes on after the replays
    assert good.command(M.MAV_CMD_DO_SET_MODE, 1, AUTO) == M.MAV_RESULT_ACCEPTED


def test_forged_future_timestamp_does_not_block_the_stream(rig):
    world, (good, _, bad) = rig
    link = world.links[0]
    # a frame signed with the wrong key claiming the good client's stream far in the future
    bad.conn.mav.signing.link_id = good.conn.mav.signing.link_id
    bad.conn.mav.signing.timestamp = good.conn.mav.signing.timestamp + 10 ** 9
    forged = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, AUTO,
                                            0, 0, 0, 0, 0)
    frame = forged.pack(bad.conn.mav)
    sock_addr = ("127.0.0.1", world.links[0].sock.getsockname()[1])
    bad.conn.port.sendto(frame, sock_addr)
    wait_for(lambda: link.stats.bad_signature >= 1, 5.0, "forgery counted",
             seen=lambda: link.stats.bad_signature, want=">= 1")
    assert int(world.vehicles[0].autopilot.mode) == LOITER
    assert good.command(M.MAV_CMD_DO_SET_MODE, 1, LOITER) == M.MAV_RESULT_ACCEPTED


def test_signed_frames_parse_and_fast_frames_match_pymavlink(scenario):
    """The unsigned fast encoder is byte-identical to pymavlink's pack for every stream."""
    world = World.from_scenario(scenario, seed=1, telemetry=False)
    world.run_for(2.0)
    from sim.link import VehicleLink

    v = world.vehicles[0]
    link = VehicleLink(v, port=free_base_port(1), listen=False, tlog_path=None,
                       epoch_utc_s=world.epoch_utc_s)
    try:
        link._t = 1.23
        ref = M.MAVLink(None, srcSystem=1, srcComponent=1)
        parser = M.MAVLink(None)
        for mid, build in link._builders.items():
            cls, args = build()
            for seq in (0, 7, 255):
                ref.seq = seq
                want = cls(*args).pack(ref)
                if cls in _FastFrames.CLASSES:
                    assert link._fast.frame(cls, args, seq) == want, cls.__name__
                assert parser.parse_buffer(want)[0].get_msgId() == mid
    finally:
        link.close()
        world.stop()


def test_key_files_and_options(tmp_path, scenario):
    raw = bytes(range(200, 232))
    (tmp_path / "raw").write_bytes(raw)
    (tmp_path / "hex").write_text(KEY.hex().upper() + "\n")
    (tmp_path / "pass").write_text("hunter2\n")
    assert load_signing_key(tmp_path / "raw") == raw
    assert load_signing_key(tmp_path / "hex") == KEY
    assert load_signing_key(tmp_path / "pass") == hashlib.sha256(b"hunter2").digest()
    (tmp_path / "empty").write_text("\n")
    for bad in ("empty", "missing"):
        with pytest.raises(SigningKeyError, match=bad):
            load_signing_key(tmp_path / bad)
    with pytest.raises(SimError, match="32 bytes"):
        World.from_scenario(scenario, telemetry=False, signing_key=b"short")
    import argparse

    parser = argparse.ArgumentParser()
    simcli.configure(parser)
    args = parser.parse_args(["--scenario", "x.toml", "--signing-key", str(tmp_path / "pass")])
    assert args.signing_key == str(tmp_path / "pass")
