"""Judging a closed-loop run from the simulator's truth, independently of harness.verdict: the
edge crossings come from shapely's intersection of the true path with each target edge (not the
verdict's sign-change interpolation of telemetry), building entries from shapely's point-in-
polygon test on every true sample. Failures say what was measured and the limit."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import LineString

from planner.planjson import plan_to_dict
from salvo.planfile import Plan, parse_plan


def plan_record(plan) -> Plan:
    """The planner's plan as every consumer reads it: through its plan.json document."""
    return parse_plan(plan_to_dict(plan), source="test")


def truth_crossing(run, aircraft) -> tuple[float, np.ndarray] | None:
    """(time from release [s], point (2,) [m]) where the true path first crosses the aircraft's
    target edge after release, or None."""
    track = run.tracks.get(aircraft.id)
    if track is None or track.truth is None:
        return None
    keep = track.truth.t_s >= 0
    t, xy = track.truth.t_s[keep], track.truth.xy_m[keep]
    edge = LineString([aircraft.target_edge.a_m, aircraft.target_edge.b_m])
    steps = shapely.linestrings(np.stack([xy[:-1], xy[1:]], axis=1))
    hits = np.flatnonzero(shapely.intersects(steps, edge))
    if not len(hits):
        return None
    k = int(hits[0])
    point = np.asarray(shapely.intersection(steps[k], edge).coords[0])
    frac = float(np.linalg.norm(point - xy[k]) / max(np.linalg.norm(xy[k + 1] - xy[k]), 1e-12))
    return float(t[k] + frac * (t[k + 1] - t[k])), point


def assert_flown_together(run, record: Plan, scenario, *, spread_s: float,
                          position_m: float | None = None) -> dict[str, float]:
    """Every aircraft's true path crosses its own edge, the crossings lie within `spread_s`,
    (with `position_m`) each within that of its planned arrival point, and no true sample
    from release to arrival lies inside a building footprint. Returns the crossing times."""
    walls = shapely.union_all(list(scenario.footprints))
    times = {}
    for ac in record.aircraft:
        hit = truth_crossing(run, ac)
        assert hit is not None, f"{ac.id}: the true path never crossed target edge " \
                                f"{ac.target_edge.index}"
        times[ac.id], point = hit
        if position_m is not None:
            miss = float(np.linalg.norm(point - np.asarray(ac.arrival_point_m)))
            assert miss <= position_m, f"{ac.id}: crossed {miss:.2f} m from the planned " \
                                       f"arrival point (limit {position_m} m)"
        truth = run.tracks[ac.id].truth
        flown = (truth.t_s >= 0) & (truth.t_s <= times[ac.id])
        inside = shapely.contains_xy(walls, truth.x_m[flown], truth.y_m[flown])
        assert not inside.any(), f"{ac.id}: {int(inside.sum())} true samples inside a " \
                                 f"building, first at {truth.xy_m[flown][inside][0]}"
    spread = max(times.values()) - min(times.values())
    assert spread <= spread_s, f"true arrival spread {spread:.3f} s > {spread_s} s: {times}"
    return times


def assert_logs_read_back(logs, sc):
    """Per aircraft a tlog pymavlink's mavlogdump.py reads — the ground's view: the read-back
    of its mission, the vehicle in AUTO, positions that agree with the truth CSV beside it."""
    from salvo.geodesy import geodetic_to_enu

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
