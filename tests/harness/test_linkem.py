"""Link emulator: real UDP through the relay; seeded loss, duplication, delay."""

import socket
import time

import pytest

from harness.linkem import Impairment, LinkemError, Relay, parse_delay


def _pair():
    """A 'vehicle' socket bound on loopback and a 'ground' socket."""
    ground = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ground.bind(("127.0.0.1", 0))
    ground.settimeout(0.5)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(0.5)
    return vehicle, ground


def _drain(sock, timeout_s=0.5):
    got = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            got.append(sock.recv(65535))
        except TimeoutError:
            break
    return got


def test_clean_relay_passes_both_ways():
    vehicle, ground = _pair()
    with Relay(("127.0.0.1", 0), ground.getsockname()) as relay:
        for i in range(20):
            vehicle.sendto(b"v%d" % i, relay.listen_address)
        up = _drain(ground)
        assert up == [b"v%d" % i for i in range(20)]
        ground.sendto(b"reply", ("127.0.0.1", relay._b.getsockname()[1]))
        assert _drain(vehicle) == [b"reply"]


def test_loss_and_duplication_are_seeded_and_counted():
    outcomes = []
    for _ in range(2):
        vehicle, ground = _pair()
        imp = Impairment(loss=0.3, dup=0.1)
        with Relay(("127.0.0.1", 0), ground.getsockname(), impairment=imp, seed=7) as relay:
            for i in range(300):
                vehicle.sendto(b"%d" % i, relay.listen_address)
                time.sleep(0.0005)
            got = _drain(ground, 1.0)
            st = relay.stats["a_to_b"]
        assert st.received == 300
        assert st.forwarded == len(got) == 300 - st.dropped + st.duplicated
        assert 60 <= st.dropped <= 120 and 10 <= st.duplicated <= 50
        outcomes.append(sorted(set(got)))
    assert outcomes[0] == outcomes[1]


def test_delay_and_reorder():
    vehicle, ground = _pair()
    imp = Impairment(delay_s=0.05, reorder=0.2)
    with Relay(("127.0.0.1", 0), ground.getsockname(), impairment=imp, seed=3) as relay:
        t0 = time.monotonic()
        vehicle.sendto(b"first", relay.listen_address)
        ground.recv(100)
        assert time.monotonic() - t0 >= 0.045
        for i in range(50):
            vehicle.sendto(b"%02d" % i, relay.listen_address)
        got = _drain(ground, 1.0)
        assert sorted(got) == [b"%02d" % i for i in range(50)] and got != sorted(got)


def test_bad_options():
    assert parse_delay("50ms±20ms") == pytest.approx((0.05, 0.02))
    assert parse_delay("0.1") == (0.1, 0.0)
    with pytest.raises(LinkemError, match="--delay: expected e.g. 50ms±20ms, got 'soon'"):
        parse_delay("soon")
    with pytest.raises(LinkemError, match=r"--loss: probability 1.5 outside \[0, 1\]"):
        Impairment(loss=1.5)
