"""ProcessWorld: vehicles split over worker processes fly exactly as in one process, answer
MAVLink on their own ports, and keep one clock."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from sim.world import TRUTH_FIELDS, SimError, WindSpec, World
from sim.world_parallel import SYNC_SLACK_S, ProcessWorld
from sim_helpers import Gcs, free_base_port

OPTIONS = dict(seed=7, wind=WindSpec(1.2, -0.6, gust_sigma_m_s=0.5), gps_noise_m=0.8,
               heading_noise_rad=0.02, speedup=math.inf, epoch_utc_s=1_800_000_000.0)


def test_split_world_flies_exactly_as_one_process(scenario):
    one = World.from_scenario(scenario, telemetry=False, **OPTIONS)
    one.run_for(40.0)
    with ProcessWorld(scenario, processes=2, telemetry=False, **OPTIONS) as split:
        split.run_for(15.0)
        split.run_for(25.0)  # two runs: the lockstep resumes where it stopped
        logs = split.truth_logs()
    assert [(ident, sysid) for ident, sysid, _ in logs] == [("A1", 1), ("A2", 2), ("A3", 3)]
    for i, (_, _, log) in enumerate(logs):
        ref = one.truth_log(i)
        assert len(ref.t_s) == 2001
        for f in TRUTH_FIELDS:
            assert np.array_equal(getattr(log, f), getattr(ref, f)), (i, f)


def test_workers_answer_on_their_ports_and_keep_one_clock(scenario):
    base = free_base_port(3)
    world = ProcessWorld(scenario, processes=2, base_port=base, **OPTIONS)
    gcs = [Gcs(base + i, sysid=i + 1) for i in range(3)]
    spreads, done = [], threading.Event()

    def watch():  # spreads of consistent snapshots (nothing moved while we read)
        while not done.is_set():
            times = world.sim_times()
            if world.sim_times() == times:
                spreads.append(max(times) - min(times))

    try:
        assert [c[2] for c in world.connection_strings()] == [
            f"udpin:0.0.0.0:{base + i}" for i in range(3)]
        watcher = threading.Thread(target=watch)
        watcher.start()
        world.run_for(60.0)
        done.set()
        watcher.join()
        assert world.sim_time == pytest.approx(60.0, abs=0.021)
        assert len(spreads) > 100
        assert max(spreads) <= SYNC_SLACK_S + 0.021  # the slack plus one physics step
        for g in gcs:  # the frames sent while running arrived, each from its own vehicle
            hb = g.heartbeat()
            assert hb.get_srcSystem() == g.sysid
            pos = g.recv("GLOBAL_POSITION_INT")
            assert 0 < pos.time_boot_ms <= 60_100
    finally:
        done.set()
        world.stop()
        for g in gcs:
            g.close()


def test_bad_split_and_busy_port_are_one_line_errors(scenario):
    with pytest.raises(SimError, match=r"processes 4 outside \[1, 3\]"):
        ProcessWorld(scenario, processes=4, **OPTIONS)
    base = free_base_port(3)
    import socket
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        blocker.bind(("0.0.0.0", base + 1))
        with pytest.raises(SimError, match=rf"cannot open UDP port {base + 1}: "):
            ProcessWorld(scenario, processes=2, base_port=base, listen=True, **OPTIONS)
    finally:
        blocker.close()
