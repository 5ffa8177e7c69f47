"""Fuzzing the mission file readers (.waypoints QGC WPL 110, QGC .plan JSON): every input —
random bytes, valid files mutated (column counts, NaN, huge numbers, wrong types, bad headers,
encodings) — either loads into items that encode as MAVLink, or raises the project's own error
(a SalvoError) with a one-line message naming the file. Never another exception, never a
warning."""

from __future__ import annotations

import copy
import json
import math
import warnings

import pytest
from fuzz_tables import ENCODINGS, encoded, mutate_rows
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge_helpers import RELEASE
from mavlink_bridge import files
from mavlink_bridge.mission import build_missions
from mavlink_bridge.wire import mavlink, mission_item_message
from salvo.errors import SalvoError

FUZZ = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
CELLS = ["nan", "NaN", "inf", "-inf", "1e400", "-1e400", "1e39", "3.4028236e38",
         "99999999999999999999", "-1", "256", "65536", "2147483648", "3.5", "", " ", "abc",
         "0x10", "1_0", "\u0661", "True", "null", "1e-400", "-0", "+5", "\x00", "é", "90.5",
         "214.7483648", "-214.7483649"]
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats()
    | st.sampled_from([10**400, 2**31, -2**31 - 1, 65536, 256, -1, 0, 1, 16, 3])
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=8) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=4),
    max_leaves=12)


NUMBERS = st.one_of(st.floats(), st.integers(-2**70, 2**70),
                    st.sampled_from([10**400, -10**400, 10**20, 2**64]),  # huge ints
                    st.sampled_from([2**31, 2**16, 256, -1, 1e39, 91.0, 215.0]),
                    st.sampled_from([True, None, "1", [1]]))


@pytest.fixture(scope="module")
def valid(plan):
    m = build_missions(plan, release_utc=RELEASE)["A2"]
    return {"waypoints": files.waypoints_text(m.items),
            "plan": files.plan_text(m.items, dialect="ardupilot"),
            "plan_px4": files.plan_text(build_missions(plan, release_utc=RELEASE,
                                                       dialect="px4")["A2"].items,
                                        dialect="px4")}


def _loads_or_fails_cleanly(path, data: bytes, reader):
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            out = reader(path)
        except SalvoError as exc:
            msg = str(exc)
            assert msg.startswith(f"{path}: "), msg
            assert len(msg.splitlines()) == 1 and "\n" not in msg, msg
            return None
    items = out[1] if reader is files.read_plan_file else out
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    for item in items:  # what loads must be sendable
        mission_item_message(item, 1, 1).pack(mav)
        assert math.isfinite(item.z)
    return items


@FUZZ
@given(data=st.binary(max_size=400))
def test_random_bytes(tmp_path, data):
    _loads_or_fails_cleanly(tmp_path / "x.waypoints", data, files.read_waypoints)
    _loads_or_fails_cleanly(tmp_path / "x.plan", data, files.read_plan_file)
    _loads_or_fails_cleanly(tmp_path / "x.waypoints", b"QGC WPL 110\n" + data,
                            files.read_waypoints)


def _wpl_header(draw, lines, row):
    lines[0] = [draw(st.sampled_from(["QGC WPL 100", "QGC WPL 110 ", "qgc wpl 110", "",
                                      "QGC WPL", "\ufeffQGC WPL 110"]))]


def _spaces(draw, lines, row):
    lines[row] = [" ".join(lines[row])]


@st.composite
def mutated_waypoints(draw, text):
    lines = [line.split("\t") for line in text.splitlines()]
    mutate_rows(draw, lines, CELLS, data_from=1,
                extra={"header": _wpl_header, "spaces": _spaces})
    return encoded(draw, lines, "\t")


@FUZZ
@given(data=st.data())
def test_mutated_waypoints(tmp_path, valid, data):
    raw = data.draw(mutated_waypoints(valid["waypoints"]))
    _loads_or_fails_cleanly(tmp_path / "m.waypoints", raw, files.read_waypoints)


def _get(node, path):
    for key in path:
        node = node[key]
    return node


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for k, v in enumerate(node):
            yield from _paths(v, (*prefix, k))


@st.composite
def mutated_plan(draw, text):
    doc = json.loads(text)
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(list(_paths(doc))))
        op = draw(st.sampled_from(["replace", "replace", "delete", "wrap", "number"]))
        if op == "number":  # aim at a numeric leaf (params, frame, command, home ...)
            numeric = [w for w in _paths(doc) if w and isinstance(_get(doc, w), (int, float))]
            if numeric:
                where = draw(st.sampled_from(numeric))
            op = "replace_number"
        if not where:
            doc = draw(JSON_VALUES) if op == "replace" else [doc]
            continue
        parent = doc
        for key in where[:-1]:
            parent = parent[key]
        key = where[-1]
        if op == "replace":
            parent[key] = draw(JSON_VALUES)
        elif op == "replace_number":
            parent[key] = draw(NUMBERS)
        elif op == "delete":
            del parent[key]
        else:
            parent[key] = [copy.deepcopy(parent[key])]
        if not isinstance(doc, (dict, list)):
            break
    out = json.dumps(doc, allow_nan=True)
    if draw(st.booleans()):  # raw damage on top: truncation or a flipped character
        cut = draw(st.integers(0, len(out)))
        junk = draw(st.sampled_from(["", "}", "]", "\"", "\\", "\x00", "é"]))
        out = out[:cut] + junk + out[cut + 1:]
    return out.encode(draw(st.sampled_from(ENCODINGS)), errors="replace")


@FUZZ
@given(data=st.data())
def test_mutated_plan(tmp_path, valid, data):
    raw = data.draw(mutated_plan(valid[data.draw(st.sampled_from(["plan", "plan_px4"]))]))
    _loads_or_fails_cleanly(tmp_path / "m.plan", raw, files.read_plan_file)


@pytest.mark.parametrize("text, where", [
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t1e300\t0\t10\t1\n", "line 2: x"),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\tnan\t0\t10\t1\n", "line 2: x"),
    ("QGC WPL 110\n0\t0\t3\t16\t1e39\t0\t0\t0\t1\t1\t10\t1\n", "line 2: param1"),
    ("QGC WPL 110\n0\t0\t3\t70000\t0\t0\t0\t0\t1\t1\t10\t1\n", "line 2: command"),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t1\t1\tnan\t1\n", "line 2: z"),
])
def test_found_waypoints_crashes_are_errors(tmp_path, text, where):
    path = tmp_path / "w.waypoints"
    path.write_text(text)
    with pytest.raises(files.MissionFileError, match=where):
        files.read_waypoints(path)


def test_nan_params_round_trip_as_qgc_null(tmp_path):
    from mavlink_bridge.wire import MissionItem

    items = (MissionItem(seq=0, current=1, frame=6, command=16, param4=math.nan, x=1, y=2,
                         z=3.0),)
    path = files.write_plan_file(tmp_path / "n.plan", items, dialect="px4")
    assert json.loads(path.read_text())["mission"]["items"][0]["params"][3] is None
    back = files.read_plan_file(path)[1]
    assert math.isnan(back[0].param4) and not back[0].differences(items[0])
    assert not files.read_waypoints(files.write_waypoints(tmp_path / "n.waypoints",
                                                          items))[0].differences(items[0])


@pytest.mark.parametrize("doc, where", [
    ('[[' * 5000, "file: not JSON"),
    ('{"fileType": "Plan", "version": 1, "mission": {"firmwareType": 12, "items": ["x"]}}',
     "item 0: expected an object"),
    ('{"fileType": "Plan", "version": 1, "mission": {"firmwareType": 12, "items": [{"type": '
     '"SimpleItem", "frame": 3, "command": "16", "autoContinue": true, "params": [0,0,0,0,1,2,'
     '3]}]}}', "item 0.command: unexpected str"),
    ('{"fileType": "Plan", "version": 1, "mission": {"firmwareType": 3, "items": [], '
     '"plannedHomePosition": [1e308, 0, 0]}}', "plannedHomePosition: x"),
    ('{"fileType": "Plan", "version": 1, "mission": {"firmwareType": 12, "items": [{"type": '
     '"SimpleItem", "frame": 3, "command": 16, "autoContinue": true, "params": [1' + "0" * 400
     + ',0,0,0,1,2,3]}]}}', r"item 0: param1 10000.*\.\.\.: not a finite float32"),
])
def test_found_plan_crashes_are_errors(tmp_path, doc, where):
    path = tmp_path / "p.plan"
    path.write_text(doc)
    with pytest.raises(files.MissionFileError, match=where):
        files.read_plan_file(path)


@FUZZ
@given(data=st.data())
def test_plan_item_fields_take_any_json_value(tmp_path, valid, data):
    doc = json.loads(valid[data.draw(st.sampled_from(["plan", "plan_px4"]))])
    mission = doc["mission"]
    for _ in range(data.draw(st.integers(1, 3))):
        where = data.draw(st.sampled_from(["frame", "command", "autoContinue", "params",
                                           "params", "params", "home", "firmwareType"]))
        value = data.draw(NUMBERS)
        item = mission["items"][data.draw(st.integers(0, len(mission["items"]) - 1))]
        if where == "params":
            item["params"][data.draw(st.integers(0, 6))] = value
        elif where == "home":
            mission["plannedHomePosition"][data.draw(st.integers(0, 2))] = value
        elif where == "firmwareType":
            mission[where] = value
        else:
            item[where] = value
    raw = json.dumps(doc, allow_nan=True).encode()
    _loads_or_fails_cleanly(tmp_path / "f.plan", raw, files.read_plan_file)
