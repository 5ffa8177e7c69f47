"""Closed loop on the ArduPlane model (`--autopilot arduplane`): sitl_strike's `salvo check`
plan flown as ArduPlane flies it — held on circles through the start poses, released into AUTO
there by the ground, kept on time by the ground's schedule keeper — arrives together. The
spread, the start poses at release and the building clearance are computed here from the
simulator's truth, not taken from the verdict."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from harness.check_cli import DEFAULT_MARGIN
from harness.closedloop import RunConfig, fly
from harness.verdict import Limits
from planner.plan import plan
from salvo.planfile import parse_plan
from salvo.scenario import load_scenario
from truth_check import assert_flown_together, assert_logs_read_back, plan_record

SITL_STRIKE = Path(__file__).resolve().parents[2] / "scenarios" / "sitl_strike.toml"
#: the arrival position limit: sitl_strike's arrivals miss their points by 3.2–4.8 m calm
#: (ArduPlane's L1 cuts the last turn of R = 105 m)
POSITION_M = 8.0
CONFIG = RunConfig(mode="mission", speedup=10.0, autopilot="arduplane",
                   limits=Limits(spread_s=0.2, position_error_m=POSITION_M))
#: what the truth must show (calm): the brief's target
SPREAD_S = 0.2


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SITL_STRIKE)


@pytest.fixture(scope="module")
def record(scenario):
    return plan_record(plan(scenario, margin=DEFAULT_MARGIN))


@pytest.fixture(scope="module")
def run(scenario, record):
    return fly(scenario, record, config=CONFIG)


def test_scenario_is_flyable_by_the_sitl_plane(scenario, record):
    lim = scenario.limits
    assert 10.0 < lim.v_min_m_s < lim.v_max_m_s < 30.0  # inside AIRSPEED_MIN..MAX
    assert lim.v_max_m_s / lim.heading_rate_max_rad_s == pytest.approx(105.0, rel=0.01)
    assert any(a.orbit.count > 0 for a in record.aircraft)  # orbits replaced by the holding


def test_calm_arrivals_together_from_the_truth(run, scenario, record):
    assert run.verdict.passed, run.verdict.reason
    times = assert_flown_together(run, record, scenario, spread_s=SPREAD_S,
                                  position_m=POSITION_M)
    for a in record.aircraft:  # and on time, not merely together
        assert abs(times[a.id] - a.arrival_time_s) <= SPREAD_S, (a.id, times[a.id])


def test_each_aircraft_passes_its_start_pose_at_its_release(run, record):
    g = run.ground
    for a in record.aircraft:
        truth = run.tracks[a.id].truth
        t_rel = g.releases_s[a.id] - g.epoch_s  # seconds from the common release
        x = float(np.interp(t_rel, truth.t_s, truth.x_m))
        y = float(np.interp(t_rel, truth.t_s, truth.y_m))
        head = float(np.interp(t_rel, truth.t_s, np.unwrap(truth.heading_rad)))
        h0 = a.start_heading_rad
        along = (x - a.start_m[0]) * math.cos(h0) + (y - a.start_m[1]) * math.sin(h0)
        across = -(x - a.start_m[0]) * math.sin(h0) + (y - a.start_m[1]) * math.cos(h0)
        course = math.degrees(math.remainder(head - h0, 2 * math.pi))
        v = float(np.interp(t_rel, truth.t_s, np.hypot(np.gradient(truth.x_m, truth.t_s),
                                                        np.gradient(truth.y_m, truth.t_s))))
        assert abs(along / v) < 1.0, (a.id, along / v)
        assert abs(across) < 10.0, (a.id, across)
        assert abs(course) < 15.0, (a.id, course)


def test_the_keeper_commanded_within_limits_and_was_heard(run):
    keeper = run.ground.keeper
    assert not [e for e in keeper.events if "silent" in e or "refused" in e], keeper.events
    for aid, v in keeper.vehicles.items():
        assert v.accepted >= 0.95 * v.sent, (aid, v.sent, v.accepted)
        speeds = [row[2] for row in v.log]
        assert min(speeds) >= 10.0 and max(speeds) <= 30.0
        gaps = np.diff([row[0] for row in v.log])
        assert gaps.max() <= 1.0 + 1e-6  # at least 1 Hz
        assert v.release_acked_s is not None


def test_cli_check_in_steady_wind_passes_judged_from_its_truth_logs(tmp_path, scenario):
    """`salvo check scenarios/sitl_strike.toml --autopilot arduplane --wind 5m@270` exits 0:
    in 5 m/s from the west the holding circles drift and the transit's airspeed varies with
    the course, and the keeper's wind-corrected commands still bring them together. The tlogs
    it keeps read back with mavlogdump (the ground's view agrees with the truth CSV beside
    each), and the truth CSVs show the crossings (first after the release epoch it reports)
    together."""
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "harness.cli", "check", str(SITL_STRIKE),
                           "--autopilot", "arduplane", "--wind", "5m@270", "--seed", "1",
                           "-o", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert_logs_read_back(out / "logs", scenario)
    report = json.loads((out / "report.json").read_text())
    epoch = report["ground_timed"]["release_epoch_sim_s"]
    record = parse_plan(json.loads((out / "plan.json").read_text()))
    times = {}
    for a in record.aircraft:
        truth = np.genfromtxt(out / "logs" / f"{a.id}.truth.csv", delimiter=",", names=True,
                              dtype=None, encoding="utf-8")
        keep = truth["t_s"] >= epoch
        t, xy = truth["t_s"][keep] - epoch, np.c_[truth["x_m"][keep], truth["y_m"][keep]]
        edge = LineString([a.target_edge.a_m, a.target_edge.b_m])
        steps = shapely.linestrings(np.stack([xy[:-1], xy[1:]], axis=1))
        k = int(np.flatnonzero(shapely.intersects(steps, edge))[0])
        hit = np.asarray(shapely.intersection(steps[k], edge).coords[0])
        frac = np.linalg.norm(hit - xy[k]) / np.linalg.norm(xy[k + 1] - xy[k])
        times[a.id] = float(t[k] + frac * (t[k + 1] - t[k]))
        walls = shapely.union_all(list(scenario.footprints))
        flown = t <= times[a.id]
        assert not shapely.contains_xy(walls, xy[flown, 0], xy[flown, 1]).any(), a.id
    spread = max(times.values()) - min(times.values())
    assert spread <= SPREAD_S, times
    assert report["arrival_spread_s"] == pytest.approx(spread, abs=0.02)
