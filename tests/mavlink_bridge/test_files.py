"""Plan → items → file → items round trips, determinism, atomic writes, MAVProxy loading."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavwp

from bridge_helpers import RELEASE
from mavlink_bridge import files
from mavlink_bridge.mission import build_missions
from mavlink_bridge.stream import build_stream
from mavlink_bridge.wire import MissionItem, mavlink

DIALECTS = ["ardupilot", "px4", "generic"]


@pytest.mark.parametrize("dialect", DIALECTS)
def test_mission_files_round_trip_exactly(plan, tmp_path, dialect):
    for aid, m in build_missions(plan, release_utc=RELEASE, dialect=dialect).items():
        wp = files.write_waypoints(tmp_path / f"{aid}.waypoints", m.items)
        qp = files.write_plan_file(tmp_path / f"{aid}.plan", m.items, dialect=dialect)
        assert files.read_waypoints(wp) == m.items
        assert files.read_plan_file(qp) == (dialect, m.items)
    assert not list(tmp_path.glob(".*tmp"))  # atomic writes leave no temp files


def test_files_are_byte_identical_for_the_same_plan(plan, tmp_path):
    texts = []
    for _ in range(2):
        m = build_missions(plan, release_utc=RELEASE)["A2"]
        texts.append((files.waypoints_text(m.items), files.plan_text(m.items, dialect="ardupilot"),
                      files.stream_text(build_stream(plan, "A2"))))
    assert texts[0] == texts[1]


def test_waypoints_load_in_mavproxy_loader(plan, tmp_path):
    m = build_missions(plan, release_utc=RELEASE)["A1"]
    path = files.write_waypoints(tmp_path / "A1.waypoints", m.items)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(m.items)
    for item, w in zip(m.items, loader.wpoints, strict=True):
        assert w.command == item.command
        if item.seq and item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
            assert abs(w.x * 1e7 - item.x) < 1 and w.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT


@pytest.mark.parametrize("kind", ["position", "velocity"])
def test_stream_csv_round_trip(plan, tmp_path, kind):
    s = build_stream(plan, "A3", rate_hz=10.0, kind=kind)
    assert files.read_stream(files.write_stream(tmp_path / "A3.csv", s)) == s
    assert s.setpoints[-1].t_s == pytest.approx(plan.by_id("A3").arrival_time_s, abs=1e-3)
    assert all(b.t_s - a.t_s <= 0.1 + 1e-9 for a, b in zip(s.setpoints, s.setpoints[1:],
                                                           strict=False))


def test_malformed_files_name_the_line(tmp_path):
    bad = tmp_path / "x.waypoints"
    bad.write_text("QGC WPL 110\n0\t0\t3\t16\n")
    with pytest.raises(files.MissionFileError, match="line 2: expected 12 columns"):
        files.read_waypoints(bad)
    bad.write_text("nope\n")
    with pytest.raises(files.MissionFileError, match="line 1"):
        files.read_waypoints(bad)


_f32 = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, width=32)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([2, 6]), st.sampled_from([16, 18, 93, 178]),
                          _f32, _f32, _f32, _f32, st.integers(-900000000, 900000000),
                          st.integers(-1800000000, 1800000000), _f32), min_size=1, max_size=8))
def test_random_items_round_trip_through_both_formats(rows):
    items = tuple(MissionItem(seq=k, current=int(k == 0), frame=f, command=c, param1=p1,
                              param2=p2, param3=p3, param4=p4, x=x if f == 6 else 0,
                              y=y if f == 6 else 0, z=z)
                  for k, (f, c, p1, p2, p3, p4, x, y, z) in enumerate(rows))
    assert files.parse_waypoints(files.waypoints_text(items)) == items
    if any(i.frame == 6 for i in items):
        assert files.parse_plan_file(files.plan_text(items, dialect="px4")) == ("px4", items)
