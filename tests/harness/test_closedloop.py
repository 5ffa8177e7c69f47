"""Closed loop: the paper_strike optimal plan (the `salvo check` default timing margin, within
the speeds ArduPlane holds) flown as MAVLink missions in the accelerated built-in simulator on
the default ArduPlane model (the ground-timed flow) — simultaneous arrival calm and in wind —,
a skewed start caught by the verdict on the idealised autopilot (whose NAV_DELAY release
follows the vehicle's clock), and the `salvo check` CLI's exit codes and reports."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from factories import PAPER
from harness.check_cli import DEFAULT_MARGIN
from harness.closedloop import Conditions, RunConfig, fly
from planner.plan import plan
from salvo.scenario import load_scenario
from truth_check import assert_flown_together, plan_record, truth_crossing

CONFIG = RunConfig(mode="mission", speedup=40.0)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(PAPER)


@pytest.fixture(scope="module")
def record(scenario):
    return plan_record(plan(scenario.held_by_arduplane(), margin=DEFAULT_MARGIN))


def test_calm_arrival_within_a_tenth_of_a_second(scenario, record):
    run = fly(scenario, record, config=CONFIG)
    assert run.verdict.passed, run.verdict.reason
    assert_flown_together(run, record, scenario, spread_s=0.1, position_m=1.5)


@pytest.mark.parametrize("wind_to_deg, seed", [
    (0.0, 1), pytest.param(90.0, 2, marks=pytest.mark.slow), (180.0, 3)])
def test_wind_and_gps_noise_within_half_a_second(scenario, record, wind_to_deg, seed):
    cond = Conditions(wind_m_s=1.524, wind_to_rad=math.radians(wind_to_deg), gps_noise_m=1.0,
                      seed=seed)
    run = fly(scenario, record, conditions=cond, config=CONFIG)
    assert run.verdict.passed, run.verdict.reason
    assert_flown_together(run, record, scenario, spread_s=0.5)


def test_start_skew_is_caught_and_names_the_aircraft(scenario, record):
    run = fly(scenario, record, conditions=Conditions(start_skew_s={"A1": 5.0}),
              config=RunConfig(mode="mission", speedup=40.0, autopilot="ideal"))
    v = run.verdict
    assert not v.passed
    assert "arrival spread" in v.reason and "A1 late by" in v.reason, v.reason
    # the truth agrees: A1 crossed its edge about 5 s after the others
    crossed = {ac.id: truth_crossing(run, ac)[0] for ac in record.aircraft}
    others = [t for aid, t in crossed.items() if aid != "A1"]
    assert crossed["A1"] - max(others) == pytest.approx(5.0, abs=0.5)


def _check(tmp_path, *extra):
    junit = tmp_path / "junit.xml"
    proc = subprocess.run([sys.executable, "-m", "harness.cli", "check", str(PAPER),
                           "-o", str(tmp_path / "out"), "--junit", str(junit), *extra],
                          capture_output=True, text=True, timeout=300)
    return proc, junit


def test_cli_check_fails_a_tight_tolerance_and_reports_the_flight(tmp_path):
    """`salvo check --wind 5@270 --gps-noise 1m --tolerance 0.001`: the flight holds the
    arrival within 0.5 s (the fourth wind direction of the test above), the 1 ms tolerance
    fails it: exit 1, a failing JUnit case, the conditions as given, no logs kept."""
    proc, junit = _check(tmp_path, "--wind", "5@270", "--gps-noise", "1m",
                         "--tolerance", "0.001", "--no-logs")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["passed"] is False
    c = report["conditions"]  # 5 ft/s from the west, as given (not "wind_to_deg": -360)
    assert (c["units"], c["wind_speed"], c["wind_from_deg"]) == ("ft", 5.0, 270.0)
    assert c["wind_m_s"] == pytest.approx(1.524) and c["gps_noise_m"] == 1.0
    assert 0.001 < report["arrival_spread_s"] <= 0.5
    assert {a["id"] for a in report["aircraft"]} == {"A1", "A2", "A3"}
    assert report["mode"] == "mission"
    root = ET.parse(junit).getroot()
    assert int(root.get("tests")) > 0 and int(root.get("failures")) >= 1
    assert not (tmp_path / "out" / "logs").exists()
