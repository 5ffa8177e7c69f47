"""MAVLink 2 signing: key files, signed uploads to a vehicle that requires signing, clear
failures without or with the wrong key, and forged / replayed frames dropped on both sides."""

from __future__ import annotations

import hashlib
import json
import socket
import time

import pytest

from bridge_helpers import free_port
from harness.cli import main
from mavlink_bridge.fleet import Fleet, parse_connect
from mavlink_bridge.link import Link, LinkError
from mavlink_bridge.protocol import MissionUploadError, upload_verified
from mavlink_bridge.wire import MissionItem, mavlink
from peer import ITEM_FIELDS
from salvo import signing

KEY = hashlib.sha256(b"salvo test key").digest()
OTHER = hashlib.sha256(b"some other key").digest()
FAST = {"attempts": 1, "timeout_s": 0.2, "item_timeout_s": 0.1, "retries": 3}


def _items(n=6):
    return tuple(MissionItem(seq=k, frame=6, command=16, x=-353632610 + k, y=1491652300, z=30.0)
                 for k in range(n))


def _tuples(items):
    return [tuple(getattr(i, f) for f in ITEM_FIELDS) for i in items]


# --- key files --------------------------------------------------------------------------


def test_key_file_forms(tmp_path):
    raw = bytes(range(200, 232))
    (tmp_path / "raw").write_bytes(raw)
    (tmp_path / "hex").write_text(raw.hex().upper() + "\n")
    (tmp_path / "pass").write_text("correct-horse\n")
    printable32 = b"abcdefghijklmnopqrstuvwxyz012345"
    (tmp_path / "p32").write_bytes(printable32)
    assert signing.load_signing_key(tmp_path / "raw") == raw
    assert signing.load_signing_key(tmp_path / "hex") == raw
    assert signing.load_signing_key(tmp_path / "pass") == hashlib.sha256(b"correct-horse").digest()
    assert signing.load_signing_key(tmp_path / "p32") == hashlib.sha256(printable32).digest()


def test_passphrase_hash_matches_mavproxy():
    from MAVProxy.modules.mavproxy_signing import SigningModule

    assert signing.passphrase_to_key("s3cret") == SigningModule.passphrase_to_key(None, "s3cret")


@pytest.mark.parametrize("content, message", [
    (None, "cannot read signing key"), (b"\n \n", "empty signing key file"),
    (b"two\nlines\n", "one line"), (b"\xff\xfe" * 5, "not a signing key")])
def test_bad_key_files_name_the_file(tmp_path, content, message):
    path = tmp_path / "key"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(signing.SigningKeyError, match=message) as info:
        signing.load_signing_key(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


# --- against a vehicle that requires signing ---------------------------------------------


def test_signed_client_uploads(peers):
    link = Link("udpin:127.0.0.1:0", signing_key=KEY)
    try:
        vehicle = peers(link.local_port, signing_key=KEY)
        ch = link.wait_vehicle(sysid=1, timeout_s=5.0)
        items = _items(20)
        upload_verified(ch, items, aircraft_id="A1", has_home=False)
        assert vehicle.items == _tuples(items)
        assert not vehicle.log.rejected  # every frame it got was validly signed
        assert link.signing_stats.good > 0 and link.signing_stats.bad_signature == 0
    finally:
        link.close()


def test_unsigned_client_fails_clearly(gcs, peers):
    vehicle = peers(gcs.local_port, signing_key=KEY)
    ch = gcs.wait_vehicle(sysid=1, timeout_s=5.0)  # its signed heartbeats are readable
    t0 = time.monotonic()
    with pytest.raises(MissionUploadError, match=r"A1: item 0: timeout: .*the vehicle signs its "
                                                 r"frames .* no signing key"):
        upload_verified(ch, _items(), aircraft_id="A1", has_home=False, **FAST)
    assert time.monotonic() - t0 < 2.0
    assert vehicle.log.rejected.get("Invalid signature", 0) > 0 and vehicle.items == []


def test_wrong_key_fails_clearly(peers):
    port = free_port()
    vehicle = peers(port, signing_key=KEY)
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=r"A1: no heartbeat .* signed with another key"):
        Fleet([parse_connect(f"A1=udpin:127.0.0.1:{port}")], heartbeat_timeout_s=0.5,
              signing_key=OTHER)
    assert time.monotonic() - t0 < 2.0
    assert vehicle.items == []


def test_signing_client_rejects_unsigned_vehicle(peers):
    port = free_port()
    peers(port)
    with pytest.raises(LinkError, match=r"no heartbeat .* unsigned \(signing not enabled"):
        Fleet([parse_connect(f"A1=udpin:127.0.0.1:{port}")], heartbeat_timeout_s=0.5,
              signing_key=KEY)


def _frame(msg, key, *, link_id=0, timestamp=None, src=(255, 190)):
    mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = signing.signing_timestamp() if timestamp is None else timestamp
    return msg.pack(mav)


def test_vehicle_drops_unsigned_wrongly_signed_and_replayed_frames(peers):
    port = free_port()
    vehicle = peers(port, signing_key=KEY)
    arm = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                               1, 0, 0, 0, 0, 0, 0)
    good = _frame(arm, KEY)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for data in (good, good, _frame(arm, OTHER), _frame(arm, None)):
            s.sendto(data, vehicle.sock.getsockname())
        deadline = time.monotonic() + 2.0
        while sum(vehicle.log.rejected.values()) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
    assert len(vehicle.log.commands[mavlink.MAV_CMD_COMPONENT_ARM_DISARM]) == 1
    assert vehicle.log.rejected == {"Invalid signature": 3}


def test_forged_frames_neither_hijack_nor_silence_the_link(peers):
    link = Link("udpin:127.0.0.1:0", signing_key=KEY)
    try:
        vehicle = peers(link.local_port, signing_key=KEY)
        ch = link.wait_vehicle(sysid=1, timeout_s=5.0)
        beat = mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)
        future = signing.signing_timestamp() + 10**12  # ~4 months ahead
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rogue:
            rogue.bind(("127.0.0.1", 0))
            for data in (_frame(beat, None, src=(1, 1)),  # unsigned, posing as the vehicle
                         _frame(beat, OTHER, timestamp=future, src=(1, 1))):  # forged, future
                rogue.sendto(data, ("127.0.0.1", link.local_port))
            deadline = time.monotonic() + 2.0
            while link.signing_stats.unsigned + link.signing_stats.bad_signature < 2 and \
                    time.monotonic() < deadline:
                time.sleep(0.01)
            # pymavlink's own check would now hold the future timestamp for stream (0, 1, 1)
            # and drop every genuine frame of the vehicle; ours verifies the signature first
            items = _items(10)
            upload_verified(ch, items, aircraft_id="A1", has_home=False)
            assert link._addresses[1] == vehicle.sock.getsockname()
        assert vehicle.items == _tuples(items)
        assert link.signing_stats.unsigned == 1 and link.signing_stats.bad_signature == 1
    finally:
        link.close()


def test_cli_signing_key(plan_doc, tmp_path, peers, capsys):
    src = tmp_path / "plan.json"
    src.write_text(json.dumps(plan_doc))
    key = tmp_path / "key"
    key.write_text("salvo-passphrase\n")
    port = free_port()
    vehicle = peers(port, signing_key=signing.passphrase_to_key("salvo-passphrase"))
    assert main(["upload", str(src), "--connect", f"A1=udpin:127.0.0.1:{port}",
                 "--signing-key", str(key)]) == 0
    assert "A1: uploaded and verified" in capsys.readouterr().out
    assert vehicle.items and not vehicle.log.rejected
    code = main(["upload", str(src), "--connect", f"A1=udpin:127.0.0.1:{port}",
                 "--signing-key", str(tmp_path / "missing")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "cannot read signing key" in err and "\n" not in err


def test_signed_upload_through_a_lossy_relay(peers):
    """Signing drops duplicated and overtaken frames as replays; the retries cover them."""
    from harness.linkem import Impairment, Relay

    link = Link("udpin:127.0.0.1:0", signing_key=KEY)
    try:
        with Relay(("127.0.0.1", 0), ("127.0.0.1", link.local_port),
                   impairment=Impairment(loss=0.1, dup=0.3, reorder=0.3), seed=5) as relay:
            vehicle = peers(relay.listen_address[1], signing_key=KEY)
            ch = link.wait_vehicle(sysid=1, timeout_s=5.0)
            items = _items(12)
            upload_verified(ch, items, aircraft_id="A1", has_home=False)
        assert vehicle.items == _tuples(items)
        assert link.signing_stats.replayed > 0 and link.signing_stats.bad_signature == 0
    finally:
        link.close()
