"""Closed loop: the paper_strike optimal plan (the `salvo check` default timing margin, within
the speeds ArduPlane holds) flown as MAVLink missions in the accelerated built-in simulator on
the default ArduPlane model (the ground-timed flow) — simultaneous arrival calm and in wind —,
a skewed start caught by the verdict on the idealised autopilot (whose NAV_DELAY release
follows the vehicle's clock), and the `salvo check` CLI's exit codes and reports."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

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


@pytest.mark.parametrize("wind_to_deg, seed", [(0.0, 1), (90.0, 2), (180.0, 3), (270.0, 4)])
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
    _assert_logs_read_back(tmp_path / "out" / "logs")

    shutil.rmtree(tmp_path / "out" / "logs")
    proc, junit = _check(tmp_path, "--tolerance", "0.001", "--no-logs")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    root = ET.parse(junit).getroot()
    assert int(root.get("failures")) >= 1
    assert not (tmp_path / "out" / "logs").exists()


def _assert_logs_read_back(logs):
    """Per aircraft a tlog pymavlink's mavlogdump.py reads — the ground's view: the read-back
    of its mission, the vehicle in AUTO, positions that agree with the truth CSV beside it."""
    import numpy as np

    from salvo.geodesy import geodetic_to_enu

    sc = load_scenario(PAPER)
    assert sorted(p.name for p in logs.iterdir()) == sorted(
        f"{a.id}{ext}" for a in sc.aircraft for ext in (".tlog", ".truth.csv"))
    dump = shutil.which("mavlogdump.py") or str(Path(sys.executable).parent / "mavlogdump.py")
    for a in sc.aircraft:
        out = subprocess.run([sys.executable, dump, "--format", "json", str(logs / f"{a.id}.tlog")],
                             capture_output=True, text=True, timeout=120, check=True).stdout
        msgs = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
        kinds = {m["meta"]["type"] for m in msgs}
        assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "MISSION_ITEM_INT", "MISSION_ACK",
                "COMMAND_ACK", "MISSION_COUNT"} <= kinds
        assert any(m["meta"]["type"] == "HEARTBEAT" and m["data"]["custom_mode"] == 10
                   for m in msgs)
        pos = [m["data"] for m in msgs if m["meta"]["type"] == "GLOBAL_POSITION_INT"]
        truth = np.genfromtxt(logs / f"{a.id}.truth.csv", delimiter=",", names=True,
                              dtype=None, encoding="utf-8")
        t = np.array([p["time_boot_ms"] for p in pos]) * 1e-3
        e, n, _ = geodetic_to_enu(sc.origin, np.array([p["lat"] for p in pos]) * 1e-7,
                                  np.array([p["lon"] for p in pos]) * 1e-7)
        keep = (t > truth["t_s"][0]) & (t < truth["t_s"][-1])
        assert keep.sum() > 100
        err = np.hypot(e[keep] - np.interp(t[keep], truth["t_s"], truth["x_m"]),
                       n[keep] - np.interp(t[keep], truth["t_s"], truth["y_m"]))
        assert np.median(err) < 1.0, np.median(err)
