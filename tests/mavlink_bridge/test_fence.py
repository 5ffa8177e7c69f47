"""Keep-outs as an autopilot fence: the simplified exclusion polygons lie between the
footprints and the keep-outs, storage is counted as ArduPilot does, and the fence uploads,
reads back and guards a flight in the simulator without tripping on the plan."""

from __future__ import annotations

import datetime as dt
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon

from factories import PAPER
from harness.closedloop import free_udp_ports
from mavlink_bridge.fence import (
    FENCE_STORAGE_BYTES,
    FenceError,
    build_fence,
    exclusion_rings,
    fence_items,
)
from mavlink_bridge.fleet import Fleet, FleetError, parse_connect
from mavlink_bridge.mission import build_missions
from mavlink_bridge.wire import mavlink as M
from planmaker import synthetic_plan
from planner.plan import plan_heuristic
from planner.planjson import plan_to_dict
from salvo.planfile import PlanFileError, parse_plan
from salvo.scenario import load_scenario
from sim import fence as simfence
from sim.world import World


@pytest.fixture(scope="module")
def paper():
    sc = load_scenario(PAPER)
    return sc, parse_plan(plan_to_dict(plan_heuristic(sc)))


def test_exclusions_lie_between_footprints_and_keepouts_and_off_the_plan(paper):
    sc, plan = paper
    fence = build_fence(plan)
    inclusion, *exclusions = fence.polygons
    assert inclusion.inclusion and not any(p.inclusion for p in exclusions)
    polys = [Polygon(p.ring_m) for p in exclusions]
    assert all(p.is_valid and p.exterior.is_ccw for p in polys)
    covered = shapely.union_all(polys)
    for k, foot in enumerate(sc.footprints):
        assert covered.covers(foot), f"footprint {k} not inside the fence"
    assert sc.keepout_union.buffer(1e-6).covers(covered)
    for a in plan.aircraft:
        path = LineString(np.column_stack([a.trajectory.x_m, a.trajectory.y_m]))
        assert not path.intersects(covered), f"{a.id}'s plan crosses an exclusion"
        assert Polygon(inclusion.ring_m).covers(path)
    # ArduPilot's storage count, and what the fence needs of the 672 bytes
    assert fence.storage_bytes == 4 + sum(2 + 8 * p.n for p in fence.polygons)
    assert fence.storage_bytes <= FENCE_STORAGE_BYTES
    items = fence_items(fence, plan)
    assert simfence.validate(items) is None
    assert simfence.storage_required(items) == fence.storage_bytes


def test_touching_buildings_merge_and_a_detailed_outline_is_simplified():
    """Two footprints whose grown outlines overlap become one polygon; a 120-gon footprint
    is cut to a handful of vertices — and stays around the footprint, inside the offset."""
    ring = [(50 + 20 * math.cos(a), 20 * math.sin(a))
            for a in np.linspace(0, 2 * math.pi, 120, endpoint=False)]
    feet = [Polygon([(0, 0), (10, 0), (10, 10), (0, 10)]),
            Polygon([(12, 0), (22, 0), (22, 10), (12, 10)]), Polygon(ring)]
    offset = 4.0
    keepouts = [f.buffer(offset, join_style="mitre", mitre_limit=3.0) for f in feet]
    rings = exclusion_rings([np.asarray(f.exterior.coords)[:-1] for f in feet],
                            [np.asarray(k.exterior.coords)[:-1] for k in keepouts], offset)
    assert len(rings) == 2
    polys = [Polygon(r) for r in rings]
    pair, circle = sorted(polys, key=lambda p: p.centroid.x)
    assert pair.covers(feet[0]) and pair.covers(feet[1]) and len(rings[0]) <= 8
    assert circle.covers(feet[2])
    assert shapely.union_all(keepouts).buffer(1e-6).covers(circle)
    assert len(np.asarray(circle.exterior.coords)) - 1 < 40


def _boxes_plan(n: int) -> dict:
    doc = synthetic_plan()
    feet = [[[x, 200.0], [x + 5, 200.0], [x + 5, 205.0], [x, 205.0]]
            for x in range(0, 20 * n, 20)]
    doc["scenario"].update(
        domain_m=[[-50, -50], [20 * n + 50, -50], [20 * n + 50, 300], [-50, 300]],
        building_offset_m=2.0, footprints_m=feet,
        keepouts_m=[list(Polygon(f).buffer(2.0, join_style="mitre").exterior.coords)[:-1]
                    for f in feet])
    return doc


def test_a_fence_larger_than_the_storage_is_refused_naming_what_it_needs():
    plan = parse_plan(_boxes_plan(30), source="city.json")  # 1 + 30 polygons of 4 vertices
    with pytest.raises(FenceError) as err:
        build_fence(plan)
    msg = str(err.value)
    assert msg.startswith("city.json: fence: 31 polygons with 124 vertices need 1058 bytes, "
                          "the autopilot holds 672")
    assert build_fence(plan, storage_capacity_bytes=1058).storage_bytes == 1058


def test_a_plan_without_keepouts_has_no_fence():
    with pytest.raises(PlanFileError, match="scenario.domain_m: missing"):
        build_fence(parse_plan(synthetic_plan()))


def test_fence_uploads_verified_and_the_planned_flight_never_trips_it(paper):
    """The optimal plan with `salvo check`'s timing margin, flown in mission mode, stays
    clear of the fence (the heuristic seed, with its instant turns, is flown up to 1.5 m from
    a footprint, deep in the offset, and is caught)."""
    from planner.plan import plan as make_plan

    sc, _ = paper
    plan = parse_plan(plan_to_dict(make_plan(sc, optimal=True, fallback="seed", margin=0.3)))
    fence = build_fence(plan)
    items = fence_items(fence, plan)
    speedup = 20.0
    world = World.from_scenario(sc, seed=2, speedup=speedup, hold=True, autopilot="ideal",
                                base_port=free_udp_ports(len(sc.aircraft)))
    world.start()
    try:
        eps = [parse_connect(f"{i}={url}") for i, _, url, _ in world.connection_strings()]
        with Fleet(eps, heartbeat_timeout_s=10.0) as fleet:
            results = fleet.upload_fence(items)
            assert all(r.n_items == len(items) for r in results.values())
            for v in world.vehicles:
                ap = v.autopilot
                assert ap.fence.active and len(ap.fence.zones.exclusions) == len(fence.polygons) - 1
                assert ap.stored(M.MAV_MISSION_TYPE_FENCE) == items
                for foot in sc.footprints:  # the vehicle's own zones hold the buildings
                    p = foot.representative_point()
                    assert ap.fence.zones.breached(p.x, p.y)
            release = float(math.ceil(world.sim_time + 6.0 * speedup))
            release_utc = dt.datetime.fromtimestamp(world.epoch_utc_s + release, dt.UTC)
            fleet.upload(build_missions(plan, release_utc=release_utc))
            deadline = time.monotonic() + 20.0
            while True:
                try:
                    fleet.start(release_by_command=False)
                    break
                except FleetError:
                    assert time.monotonic() < deadline, "vehicles never became armable"
                    time.sleep(0.2)
            end = release + plan.arrival_time_s  # after the arrival the mission is over
            while world.sim_time < end:
                assert time.monotonic() < deadline + 30.0
                time.sleep(0.02)
            counts = {v.ident: v.autopilot.fence.state.count for v in world.vehicles}
            modes = {v.ident: v.autopilot.mode.name for v in world.vehicles}
        assert counts == dict.fromkeys(counts, 0), f"fence breached: {counts}"
        assert modes == dict.fromkeys(modes, "AUTO")
    finally:
        world.stop()


def test_a_vehicle_flown_into_a_building_is_caught_by_the_plans_fence(paper):
    """The fence built from the plan, stored in a simulated vehicle, enabled: a mission
    straight at a building's centre is caught on its way in (STATUSTEXT, RTL)."""
    sys_path = str(Path(__file__).resolve().parents[1] / "sim")
    if sys_path not in sys.path:
        sys.path.insert(0, sys_path)
    from sim.autopilot import Mode
    from sim_helpers import home_item, quiet_world, waypoint

    sc, plan = paper
    full = build_fence(plan)  # its exclusions only: this vehicle starts by the domain's edge
    items = fence_items(replace(full, polygons=full.polygons[1:]), plan)
    world = quiet_world(sc, seed=11, vehicles=1, hold=False)
    ap = world.vehicles[0].autopilot
    assert ap.commit_mission(M.MAV_MISSION_TYPE_FENCE, items) == M.MAV_MISSION_ACCEPTED
    assert ap.params.set("FENCE_ENABLE", 1.0) is None
    inner = [f for f in sc.footprints if f.distance(sc.domain.exterior) > 40.0]
    foot = min(inner, key=lambda f: f.distance(shapely.Point(sc.aircraft[0].start_m)))
    c = foot.centroid
    ap.commit_mission(0, (home_item(), waypoint(sc, 1, c.x, c.y)))
    world.run_for(2.0)
    assert ap.arm(True, force=False)[0] == M.MAV_RESULT_ACCEPTED
    assert ap.set_mode(int(Mode.AUTO))[0] == M.MAV_RESULT_ACCEPTED
    texts = []
    for _ in range(400):
        world.run_for(0.1)
        texts += [e[2] for e in ap.events if e[0] == "text"]
        ap.events.clear()
        if ap.mode == Mode.RTL:
            break
    assert ap.mode == Mode.RTL and "Polygon fence breached" in texts
    log = world.truth_log(0)
    here = shapely.Point(log.x_m[-1], log.y_m[-1])
    assert sc.keepout_union.covers(here) and here.distance(foot) < sc.building_offset_m


def test_cli_upload_fence_against_the_simulator(paper, tmp_path, capsys):
    from harness.cli import main
    from planner.planjson import dumps_plan

    sc, _ = paper
    src = tmp_path / "plan.json"
    src.write_text(dumps_plan(plan_heuristic(sc)))
    world = World.from_scenario(sc, seed=2, speedup=5.0, hold=True,
                                base_port=free_udp_ports(len(sc.aircraft)))
    world.start()
    try:
        connects = [f"--connect={i}={url}" for i, _, url, _ in world.connection_strings()]
        assert main(["upload", str(src), *connects, "--fence"]) == 0
    finally:
        world.stop()
    out = capsys.readouterr().out
    for v in world.vehicles:
        assert f"{v.ident}: fence of 13 polygons (69 vertices, 582 bytes) uploaded, verified " \
               "and enabled" in out
        assert v.autopilot.fence.active and len(v.autopilot.mission.items) > 1
