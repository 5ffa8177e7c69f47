"""Setpoint streams: resampling, type masks, one-clock player, lag correction, link drop."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from bridge_helpers import free_port
from mavlink_bridge.fleet import Fleet, parse_connect
from mavlink_bridge.player import StreamPlayer
from mavlink_bridge.stream import build_stream, build_streams
from mavlink_bridge.wire import TYPE_MASK_POSITION, TYPE_MASK_VELOCITY, mavlink


def test_stream_resamples_the_trajectory(plan):
    s = build_stream(plan, "A1", rate_hz=10.0)
    t = np.array([sp.t_s for sp in s.setpoints])
    assert np.allclose(np.diff(t)[:-1], 0.1) and t[0] == 0.0
    speeds = [np.hypot(sp.vn_m_s, sp.ve_m_s) for sp in s.setpoints]
    assert np.allclose(speeds, 9.144, atol=2e-3)
    # A1 starts heading east: yaw 90° from north, orbiting ccw → negative NED yaw rate
    assert s.setpoints[0].yaw_rad == pytest.approx(np.pi / 2, abs=1e-6)
    assert s.setpoints[1].yaw_rate_rad_s < 0
    assert s.type_mask == TYPE_MASK_POSITION
    assert build_stream(plan, "A1", kind="velocity").type_mask == TYPE_MASK_VELOCITY


@pytest.fixture
def two_vehicles(peers):
    ports = [free_port(), free_port()]
    vehicles = [peers(p, sysid=k + 1) for k, p in enumerate(ports)]
    fleet = Fleet([parse_connect(f"A{k + 1}=udpin:127.0.0.1:{p}")
                   for k, p in enumerate(ports)], heartbeat_timeout_s=5.0)
    yield fleet, vehicles
    fleet.close()


@pytest.mark.parametrize("kind", ["position", "velocity"])
def test_player_sends_every_stream_on_one_clock(plan, two_vehicles, kind):
    fleet, vehicles = two_vehicles
    streams = {aid: s for aid, s in build_streams(plan, rate_hz=20.0, kind=kind).items()
               if aid in ("A1", "A2")}
    player = StreamPlayer(fleet, streams, origin=plan.origin, link_timeout_s=1.0)
    outcomes = player.play(until_s=1.0)
    want = "SET_POSITION_TARGET_GLOBAL_INT" if kind == "position" else \
        "SET_POSITION_TARGET_LOCAL_NED"
    for v, aid in zip(vehicles, ("A1", "A2"), strict=True):
        got = [(t, m) for t, k, m in v.log.setpoints if k == want]
        assert 15 <= len(got) <= 22 and outcomes[aid].stopped.startswith("stream ended")
        assert all(m.type_mask == streams[aid].type_mask for _, m in got)
        gaps = np.diff([t for t, _ in got])
        assert np.max(gaps) < 0.12
        assert v.custom_mode == 12  # hold (LOITER) at the end
    t1 = [t for t, k, _ in vehicles[0].log.setpoints]
    t2 = [t for t, k, _ in vehicles[1].log.setpoints]
    assert abs(t1[0] - t2[0]) < 0.02  # one clock


def test_velocity_stream_corrects_along_track_lag(plan, two_vehicles):
    fleet, vehicles = two_vehicles  # scripted vehicles never move: lag grows
    streams = {"A1": build_stream(plan, "A1", rate_hz=20.0, kind="velocity")}
    StreamPlayer(fleet, streams, origin=plan.origin, max_correction_m_s=2.0).play(until_s=1.5)
    last = vehicles[0].log.setpoints[-1][2]
    assert np.hypot(last.vx, last.vy) == pytest.approx(9.144 + 2.0, abs=0.05)


def test_player_holds_when_the_link_drops(plan, two_vehicles):
    fleet, vehicles = two_vehicles
    streams = {aid: build_stream(plan, aid, rate_hz=20.0) for aid in ("A1", "A2")}
    player = StreamPlayer(fleet, streams, origin=plan.origin, link_timeout_s=0.4)
    threading.Timer(0.5, lambda: setattr(vehicles[1].faults, "mute", True)).start()
    t0 = time.monotonic()
    out = player.play(until_s=2.0)
    assert time.monotonic() - t0 < 3.0
    assert out["A2"].stopped.startswith("link lost") and out["A1"].stopped.startswith("stream")
    assert out["A2"].hold_result == "timeout after 2 retries"  # it cannot answer any more
    modes = [c for c in vehicles[1].log.commands.get(mavlink.MAV_CMD_DO_SET_MODE, [])]
    assert modes  # the hold command reached the vehicle
    n_after = [t for t, _, _ in vehicles[1].log.setpoints if t > t0 + 1.0]
    assert not n_after
