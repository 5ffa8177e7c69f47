"""Verdict: arrival instants interpolated at the edge crossing, errors against the plan."""

import dataclasses
import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from shapely.geometry import box

from harness.verdict import Limits, Track, edge_crossing, judge, write_junit, write_report
from salvo.history import StateHistory
from truth_check import plan_record


@pytest.fixture(scope="module")
def record(paper_plan):
    return plan_record(paper_plan)


def _track(ac, delay_s=0.0, overshoot_s=2.0, dt=0.1):
    """The planned trajectory sampled every dt, continued straight past the edge."""
    tr = ac.trajectory
    t = np.arange(0.0, tr.t_s[-1] + overshoot_s, dt)
    x = np.interp(t, tr.t_s, tr.x_m)
    y = np.interp(t, tr.t_s, tr.y_m)
    h = np.interp(t, tr.t_s, tr.heading_rad)
    past = t > tr.t_s[-1]
    v = tr.speed_m_s[-1]
    x[past] += v * (t[past] - tr.t_s[-1]) * np.cos(tr.heading_rad[-1])
    y[past] += v * (t[past] - tr.t_s[-1]) * np.sin(tr.heading_rad[-1])
    return Track(t + delay_s, x, y, h, aircraft_id=ac.id,
                 truth=StateHistory(t + delay_s, x, y, h))


def test_planned_tracks_pass(record, paper_scenario):
    tracks = {ac.id: _track(ac) for ac in record.aircraft}
    v = judge(record, tracks, list(paper_scenario.footprints))
    assert v.passed, v.reason
    assert v.arrival_spread_s < 1e-3
    for a in v.aircraft:
        assert a.arrived and abs(a.lateness_s) < 1e-3
        assert a.position_error_m < 1e-3 and a.heading_error_deg < 0.5
        assert a.building_entries == 0
        assert a.min_footprint_clearance_m > 0


def test_a_late_aircraft_fails_by_name(record, paper_scenario):
    tracks = {ac.id: _track(ac, delay_s=5.0 if ac.id == "A2" else 0.0)
              for ac in record.aircraft}
    v = judge(record, tracks, list(paper_scenario.footprints))
    assert not v.passed
    assert v.reason == "arrival spread 5.00 s > 0.50 s: A2 late by 5.00 s"


def test_missing_arrival_and_building_entry(record):
    ac = record.aircraft[0]
    full = _track(ac)
    cut = full.t_s < 10.0
    short = Track(full.t_s[cut], full.x_m[cut], full.y_m[cut], full.heading_rad[cut],
                  aircraft_id=ac.id, truth=StateHistory(full.t_s[cut], full.x_m[cut],
                                                        full.y_m[cut], full.heading_rad[cut]))
    x0, y0 = full.truth.xy_m[50]
    wall = box(x0 - 1, y0 - 1, x0 + 1, y0 + 1)
    v = judge(dataclasses.replace(record, aircraft=(ac,)), {ac.id: short}, [wall])
    assert not v.passed and v.arrival_spread_s is None
    assert v.aircraft[0].building_entries == 1
    assert {c.name for c in v.checks if not c.passed} == {"arrived", "building_entries"}


def test_crossing_is_interpolated():
    tr = Track(np.array([0.0, 1.0]), np.array([0.0, 0.0]), np.array([-1.0, 3.0]),
               np.array([np.pi / 2, np.pi / 2]), aircraft_id="X")
    t, p, h = edge_crossing(tr, (-1, 0), (1, 0))
    assert t == pytest.approx(0.25) and p == pytest.approx([0, 0])
    assert edge_crossing(tr, (5, 0), (6, 0)) is None


def test_report_and_junit(record, paper_scenario, tmp_path):
    tracks = {ac.id: _track(ac, delay_s=1.0 if ac.id == "A3" else 0.0)
              for ac in record.aircraft}
    v = judge(record, tracks, list(paper_scenario.footprints), limits=Limits(spread_s=0.5))
    write_report(v, tmp_path / "report.json")
    write_junit(v, tmp_path / "junit.xml")
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["passed"] is False and rep["arrival_spread_s"] == pytest.approx(1.0, abs=1e-3)
    assert {a["id"] for a in rep["aircraft"]} == {"A1", "A2", "A3"}
    for a in rep["aircraft"]:
        assert {"arrived", "arrival_time_s", "position_error_m", "heading_error_deg"} <= set(a)
    root = ET.parse(tmp_path / "junit.xml").getroot()
    failed = [(c.get("classname"), c.get("name")) for c in root.iter("testcase")
              if c.find("failure") is not None]
    assert failed == [("salvo.check.team", "arrival_spread_s")]
    names = {(c.get("classname"), c.get("name")) for c in root.iter("testcase")}
    assert ("salvo.check.A2", "position_error_m") in names
