"""The bridge against the simulator: upload, start and fly with both backends."""

from __future__ import annotations

import datetime as dt
import math
import time

import pytest

from factories import PAPER
from harness.closedloop import free_udp_ports
from mavlink_bridge.fleet import Fleet, FleetError, parse_connect
from mavlink_bridge.mission import build_missions
from planner.plan import plan_heuristic
from planner.planjson import plan_to_dict
from salvo.ardupilot_mission import stored_mission
from salvo.planfile import parse_plan
from salvo.scenario import load_scenario
from sim.world import World

SPEEDUP = 20.0


def _fleet(backend, endpoints):
    if backend == "mavsdk":
        pytest.importorskip("mavsdk")
        from mavlink_bridge.mavsdk_backend import MavsdkFleet

        return MavsdkFleet(endpoints, heartbeat_timeout_s=15.0)
    return Fleet(endpoints, heartbeat_timeout_s=10.0)


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_upload_start_and_fly_against_the_simulator(backend):
    sc = load_scenario(PAPER)
    bridge_plan = parse_plan(plan_to_dict(plan_heuristic(sc)))
    world = World.from_scenario(sc, seed=2, speedup=SPEEDUP, hold=True, autopilot="ideal",
                                base_port=free_udp_ports(len(sc.aircraft)))
    world.start()
    try:
        endpoints = [parse_connect(f"{i}={url}") for i, _, url, _ in world.connection_strings()]
        with _fleet(backend, endpoints) as fleet:
            release = float(math.ceil(world.sim_time + 6.0 * SPEEDUP))
            release_utc = dt.datetime.fromtimestamp(world.epoch_utc_s + release, dt.UTC)
            missions = build_missions(bridge_plan, release_utc=release_utc)
            fleet.upload(missions)
            deadline = time.monotonic() + 20.0
            while True:  # arming is refused until each vehicle's navigation has converged
                try:
                    report = fleet.start(release_by_command=False)
                    break
                except FleetError:
                    assert time.monotonic() < deadline, "vehicles never became armable"
                    time.sleep(0.2)
            assert report.skew_s < 0.05
            while world.sim_time < release + 5.0:
                assert time.monotonic() < deadline + 30.0
                time.sleep(0.05)
        for i, a in enumerate(sc.aircraft):
            ap = world.vehicles[i].autopilot
            uploaded = missions[a.id].items
            flown = ap.mission.items
            # the vehicle keeps ArduPlane's stored form and its own home as seq 0
            assert flown == stored_mission(uploaded, home=ap._home_geo())
            assert [(m.command, m.x, m.y) for m in flown[1:]] == \
                [(m.command, m.x, m.y) for m in uploaded[1:]]
            assert ap.released_at == pytest.approx(release, abs=0.05)
            log = world.truth_log(i)
            moved = math.hypot(log.x_m[-1] - a.start_m[0], log.y_m[-1] - a.start_m[1])
            assert moved > 10.0
    finally:
        world.stop()
