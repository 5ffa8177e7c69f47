"""Closed loop: the paper_strike optimal plan (the `salvo check` default timing margin) flown
as MAVLink missions in the accelerated built-in simulator — simultaneous arrival calm and in
wind, a skewed start caught by the verdict, and the `salvo check` CLI's exit codes and
reports."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from factories import PAPER
from planner.plan import plan
from planner.planjson import plan_to_dict
from salvo.check_cli import DEFAULT_MARGIN
from salvo.closedloop import Conditions, RunConfig, fly
from salvo.scenario import load_scenario

CONFIG = RunConfig(mode="mission", speedup=40.0)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(PAPER)


@pytest.fixture(scope="module")
def plan_doc(scenario):
    return plan_to_dict(plan(scenario, margin=DEFAULT_MARGIN))


def _assert_within_limits(verdict, spread_s: float) -> None:
    assert verdict.passed, verdict.reason
    assert verdict.arrival_spread_s <= spread_s, verdict.reason
    for a in verdict.aircraft:
        assert a.arrived, a
        assert a.position_error_m <= 1.5, a
        assert a.heading_error_deg <= 10.0, a
        assert a.building_entries == 0, a


def test_calm_arrival_within_a_tenth_of_a_second(scenario, plan_doc):
    run = fly(scenario, plan_doc, config=CONFIG)
    _assert_within_limits(run.verdict, 0.1)


@pytest.mark.parametrize("wind_to_deg, seed", [(0.0, 1), (90.0, 2), (180.0, 3), (270.0, 4)])
def test_wind_and_gps_noise_within_half_a_second(scenario, plan_doc, wind_to_deg, seed):
    cond = Conditions(wind_m_s=1.524, wind_to_rad=math.radians(wind_to_deg), gps_noise_m=1.0,
                      seed=seed)
    run = fly(scenario, plan_doc, conditions=cond, config=CONFIG)
    _assert_within_limits(run.verdict, 0.5)


def test_start_skew_is_caught_and_names_the_aircraft(scenario, plan_doc):
    run = fly(scenario, plan_doc, conditions=Conditions(start_skew_s={"A1": 5.0}),
              config=CONFIG)
    v = run.verdict
    assert not v.passed
    assert "arrival spread" in v.reason and "A1 late by" in v.reason, v.reason
    a1 = next(a for a in v.aircraft if a.id == "A1")
    assert a1.lateness_s == pytest.approx(5.0, abs=0.5)


def _check(tmp_path, *extra):
    junit = tmp_path / "junit.xml"
    proc = subprocess.run([sys.executable, "-m", "salvo.cli", "check", str(PAPER),
                           "-o", str(tmp_path / "out"), "--junit", str(junit), *extra],
                          capture_output=True, text=True, timeout=300)
    return proc, junit


def test_cli_check_passes_then_fails_a_tight_tolerance(tmp_path):
    proc, junit = _check(tmp_path, "--wind", "5@270", "--gps-noise", "1m")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["passed"] is True
    c = report["conditions"]  # 5 ft/s from the west, as given (not "wind_to_deg": -360)
    assert (c["units"], c["wind_speed"], c["wind_from_deg"]) == ("ft", 5.0, 270.0)
    assert c["wind_m_s"] == pytest.approx(1.524) and c["gps_noise_m"] == 1.0
    assert report["arrival_spread_s"] <= 0.5
    assert {a["id"] for a in report["aircraft"]} == {"A1", "A2", "A3"}
    assert report["mode"] == "mission"
    root = ET.parse(junit).getroot()
    assert int(root.get("failures")) == 0 and int(root.get("tests")) > 0

    proc, junit = _check(tmp_path, "--tolerance", "0.001")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    root = ET.parse(junit).getroot()
    assert int(root.get("failures")) >= 1
