"""World clock and logs: paced runs fly what accelerated ones fly, a paced world behind the wall
clock catches up or drops sim time (`max_lag_s`), tlogs are stamped with sim-time UTC, the
physics rate has its floor, and the CLI options reach the vehicles."""

from __future__ import annotations

import contextlib
import csv
import io
import math
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil

from harness.cli import main
from salvo.missionitem import MissionItem, mavlink
from sim.autopilot import Mode
from sim.world import SimError, WindSpec, World
from sim_helpers import SCENARIO, free_base_port, home_item, speed_item, waypoint

EPOCH = 1_800_000_000.0


def _released_truth(scenario, speedup: float):
    """Truth x, y after a NAV_DELAY release 2.013 s after the mission start, in gusts."""
    world = World.from_scenario(scenario, seed=11, hold=True, speedup=speedup,
                                telemetry=False, gps_noise_m=0.7, heading_noise_rad=0.02,
                                wind=WindSpec(1.0, -0.5, gust_sigma_m_s=0.6),
                                epoch_utc_s=EPOCH)
    ap = world.vehicles[0].autopilot
    ap.commit_mission(0, (home_item(),
                          MissionItem(1, 2, mavlink.MAV_CMD_NAV_DELAY, param1=2.013),
                          speed_item(2, 7.0), waypoint(scenario, 3, 200, 60)))
    world.run_for(1.0)
    ap.arm(True, force=False)
    ap.set_mode(int(Mode.AUTO))
    start = world.sim_time
    world.run_for(6.0)
    log = world.truth_log(0)
    after = log.t_s > start + 2.013 + 1e-6
    return log.t_s[after], log.x_m[after], log.y_m[after]


def test_paced_run_flies_what_the_accelerated_run_flies(scenario):
    fast = _released_truth(scenario, math.inf)
    paced = _released_truth(scenario, 20.0)
    assert len(fast[0]) > 150
    for a, b in zip(fast, paced, strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("max_lag_s", [0.5, 0.05])
def test_paused_world_catches_up_within_its_lag_and_drops_the_rest(scenario, max_lag_s):
    """A paced world (10x) held 0.3 s wall by one slow step: within max_lag_s of the wall
    clock it catches up (flat out), beyond it it drops the sim time and runs on at 10x from
    where it is, so that a client on the sim clock sees no burst."""
    world = World.from_scenario(scenario, seed=1, speedup=10.0, telemetry=False)
    world.max_lag_s = max_lag_s
    vehicle, stall = world.vehicles[0], threading.Event()
    advance = vehicle.advance

    def slow_once(t):
        if stall.is_set():
            stall.clear()
            time.sleep(0.3)
        advance(t)

    vehicle.advance = slow_once
    t0 = time.perf_counter()
    world.start()
    try:
        time.sleep(0.2)
        stall.set()
        time.sleep(0.6)
        lost = 10.0 * (time.perf_counter() - t0) - world.sim_time  # sim s behind the wall
    finally:
        world.stop()
    if max_lag_s > 0.3:
        assert lost < 0.5, lost  # caught up with the wall clock
    else:  # dropped all but the lag of the pause's 3 sim seconds
        assert 10.0 * (0.3 - max_lag_s) - 0.5 < lost < 3.5, lost


def test_tlogs_are_stamped_with_sim_time_utc(scenario, tmp_path):
    base = free_base_port(3)
    world = World.from_scenario(scenario, seed=1, speedup=math.inf, base_port=base,
                                tlog_dir=tmp_path, epoch_utc_s=EPOCH)
    try:
        world.run_for(5.0)
    finally:
        world.stop()
    for ident in ("A1", "A2", "A3"):
        log = mavutil.mavlink_connection(str(tmp_path / f"{ident}.tlog"))
        stamps, boots = [], []
        while (msg := log.recv_match(type="GLOBAL_POSITION_INT")) is not None:
            stamps.append(msg._timestamp)
            boots.append(msg.time_boot_ms)
        assert len(stamps) == pytest.approx(50, abs=1)
        assert stamps == sorted(stamps)
        # each frame is stamped at the sim instant it reports, as UTC from the sim epoch
        assert np.allclose(np.array(stamps) - EPOCH, np.array(boots) / 1000.0, atol=1e-3)


def test_physics_rate_floor(scenario):
    with pytest.raises(SimError, match=r"physics_hz 40 outside \[50, 2000\]"):
        World.from_scenario(scenario, physics_hz=40, telemetry=False)


def test_cli_options_reach_the_vehicles(tmp_path):
    base = free_base_port(4)
    truth = tmp_path / "truth.csv"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["sim", str(SCENARIO), "--vehicles", "4", "--seed", "3",
                     "--hold", "--listen", "--wind", "5@270", "--gusts", "0.5m",
                     "--gust-tau", "3", "--gps-noise", "1m", "--speedup", "0",
                     "--duration", "5", "--base-port", str(base), "--truth-csv", str(truth)])
    assert code == 0
    lines = out.getvalue().splitlines()
    assert lines[3] == (f"A1-4 sysid 4: udpout:127.0.0.1:{base + 3}  "
                        f"(MAVSDK udpout://127.0.0.1:{base + 3})")
    assert "hold on" in lines[4] and "speedup inf" in lines[4]
    with truth.open() as f:
        rows = list(csv.DictReader(f))
    assert sorted({r["id"] for r in rows}) == ["A1", "A1-4", "A2", "A3"]
    for ident in ("A1", "A1-4"):  # held at their start pose all along: no mission released them
        xs = {r["x_m"] for r in rows if r["id"] == ident}
        assert len(xs) == 1
