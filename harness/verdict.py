"""Verdict stage: judge a flown plan — simultaneous arrival, terminal errors, building entries.

Arrival is the instant an aircraft's track crosses its target edge, interpolated linearly
between samples (never MISSION_ITEM_REACHED: autopilots accept waypoints early). Times are
seconds from the common release (t = 0 of the plan). Every figure is reported with its limit.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon

from salvo.atomic import write_atomic
from salvo.history import StateHistory
from salvo.planfile import Plan


@dataclass(frozen=True)
class Limits:
    """Pass/fail limits of a closed-loop check."""

    spread_s: float = 0.5
    position_error_m: float = 1.5
    heading_error_deg: float = 10.0


@dataclass(frozen=True, eq=False)
class Track(StateHistory):
    """One aircraft's flown track: its state history as the ground sees it (telemetry, seconds
    from release, local ENU metres, course as the heading), and `truth`, the simulator's true
    history on the same time base (for building entries), or None. Building entries count
    from release to arrival: what an aircraft does after it crossed its edge is not part of
    the plan."""

    aircraft_id: str = ""
    truth: StateHistory | None = None


@dataclass(frozen=True)
class Arrival:
    """Where and when one aircraft crossed its target edge, and its errors against the plan."""

    id: str
    arrived: bool
    arrival_time_s: float | None
    planned_arrival_time_s: float
    lateness_s: float | None
    position_error_m: float | None
    heading_error_deg: float | None
    building_entries: int
    min_footprint_clearance_m: float | None
    offset_margin_used_m: float | None


@dataclass(frozen=True)
class Check:
    """One pass/fail figure: name, aircraft (None for team checks), value and limit."""

    name: str
    aircraft: str | None
    value: float | None
    limit: float | None
    passed: bool
    message: str


@dataclass(frozen=True)
class Verdict:
    """All checks of one run; `reason` is the one-line summary of the first failure."""

    passed: bool
    arrival_spread_s: float | None
    building_entries: int
    aircraft: tuple[Arrival, ...]
    checks: tuple[Check, ...]
    limits: Limits
    reason: str
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "passed": self.passed,
            "reason": self.reason,
            "arrival_spread_s": self.arrival_spread_s,
            "building_entries": self.building_entries,
            "limits": asdict(self.limits),
            "aircraft": [asdict(a) for a in self.aircraft],
            "checks": [asdict(c) for c in self.checks],
            **self.extra,
        }


def edge_crossing(track: Track, a_m, b_m) -> tuple[float, np.ndarray, float] | None:
    """First crossing of segment a–b [m] by the track: (time [s], point (2,) [m], heading
    [rad] interpolated), or None if the track never crosses it."""
    p = np.column_stack([track.x_m, track.y_m])
    a, b = np.asarray(a_m, float), np.asarray(b_m, float)
    e = b - a
    side = e[0] * (p[:, 1] - a[1]) - e[1] * (p[:, 0] - a[0])
    flips = np.flatnonzero((side[:-1] != 0) & (np.sign(side[:-1]) != np.sign(side[1:])))
    for i in flips:
        p0, p1 = p[i], p[i + 1]
        f = side[i] / (side[i] - side[i + 1])
        x = p0 + f * (p1 - p0)
        along = float(np.dot(x - a, e) / np.dot(e, e))
        if 0.0 <= along <= 1.0:
            t = float(track.t_s[i] + f * (track.t_s[i + 1] - track.t_s[i]))
            h0, h1 = track.heading_rad[i], track.heading_rad[i + 1]
            dh = math.remainder(float(h1 - h0), 2 * math.pi)
            return t, x, float(h0 + f * dh)
    return None


def judge(plan: Plan, tracks: dict[str, Track], footprints: list[Polygon], *,
          limits: Limits = Limits(), extra: dict | None = None) -> Verdict:
    """Judge the tracks of every planned aircraft against the plan."""
    arrivals, checks = [], []
    raw = shapely.union_all(footprints) if footprints else Polygon()
    offset = plan.building_offset_m
    for ac in plan.aircraft:
        ident = ac.id
        planned = ac.arrival_time_s
        track = tracks.get(ident)
        hit = None if track is None else edge_crossing(track, ac.target_edge.a_m,
                                                       ac.target_edge.b_m)
        entries, clearance = _building_use(track, raw, None if hit is None else hit[0])
        if hit is None:
            arrivals.append(Arrival(ident, False, None, planned, None, None, None, entries,
                                    clearance, _margin(clearance, offset)))
            checks.append(Check("arrived", ident, None, None, False,
                                f"{ident} never crossed its target edge"))
            continue
        t, point, heading = hit
        pos_err = float(np.linalg.norm(point - np.asarray(ac.arrival_point_m)))
        head_err = abs(math.degrees(math.remainder(heading - ac.arrival_heading_rad,
                                                   2 * math.pi)))
        arrivals.append(Arrival(ident, True, t, planned, t - planned, pos_err, head_err,
                                entries, clearance, _margin(clearance, offset)))
        checks.append(Check("arrived", ident, t, None, True, f"{ident} arrived at {t:.3f} s"))
        checks.append(Check("position_error_m", ident, pos_err, limits.position_error_m,
                            pos_err <= limits.position_error_m,
                            f"{ident} position error {pos_err:.2f} m "
                            f"{'<=' if pos_err <= limits.position_error_m else '>'} "
                            f"{limits.position_error_m:.2f} m"))
        checks.append(Check("heading_error_deg", ident, head_err, limits.heading_error_deg,
                            head_err <= limits.heading_error_deg,
                            f"{ident} heading error {head_err:.1f} deg "
                            f"{'<=' if head_err <= limits.heading_error_deg else '>'} "
                            f"{limits.heading_error_deg:.1f} deg"))
    for arr in arrivals:
        checks.append(Check("building_entries", arr.id, float(arr.building_entries), 0.0,
                            arr.building_entries == 0,
                            f"{arr.id} entered a building footprint {arr.building_entries} "
                            "time(s)" if arr.building_entries else
                            f"{arr.id} entered no building"))
    spread = _spread(arrivals)
    if spread is not None:
        ok = spread <= limits.spread_s
        msg = f"arrival spread {spread:.2f} s {'<=' if ok else '>'} {limits.spread_s:.2f} s"
        if not ok:
            worst = max((a for a in arrivals if a.arrived), key=lambda a: abs(a.lateness_s))
            word = "late" if worst.lateness_s > 0 else "early"
            msg += f": {worst.id} {word} by {abs(worst.lateness_s):.2f} s"
        checks.append(Check("arrival_spread_s", None, spread, limits.spread_s, ok, msg))
    failed = [c for c in checks if not c.passed]
    spread_fail = [c for c in failed if c.name == "arrival_spread_s"]
    reason = (spread_fail or failed)[0].message if failed else \
        f"all {len(arrivals)} aircraft arrived within {spread:.3f} s"
    return Verdict(not failed, spread, sum(a.building_entries for a in arrivals),
                   tuple(arrivals), tuple(checks), limits, reason, extra or {})


def _spread(arrivals) -> float | None:
    times = [a.arrival_time_s for a in arrivals if a.arrived]
    if len(times) != len(arrivals) or not times:
        return None
    return float(max(times) - min(times))


def _building_use(track: Track | None, raw, until_s: float | None) -> tuple[int, float | None]:
    """(entries into a raw footprint, smallest distance to one [m]) of the truth from release
    until `until_s` (the arrival; None = the whole track)."""
    if track is None or track.truth is None or raw.is_empty:
        return 0, None
    keep = track.truth.t_s >= 0.0
    if until_s is not None:
        keep &= track.truth.t_s <= until_s
    xy = track.truth.xy_m[keep]
    if len(xy) < 2:
        return 0, None
    pts = shapely.points(xy)
    inside = shapely.contains_xy(raw, xy[:, 0], xy[:, 1])
    entries = int(np.count_nonzero(inside[1:] & ~inside[:-1]) + int(inside[0]))
    return entries, float(shapely.distance(pts, raw).min())


def _margin(clearance: float | None, offset: float) -> float | None:
    """How much of the safety offset the flight used [m] (0 = never closer than the offset)."""
    if clearance is None:
        return None
    return max(0.0, offset - clearance)


def write_report(verdict: Verdict, path) -> None:
    """report.json, atomically."""
    write_atomic(path, json.dumps(verdict.to_dict(), indent=2, sort_keys=True,
                                  default=_jsonable) + "\n")


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_junit(verdict: Verdict, path, *, suite: str = "salvo.check") -> None:
    """JUnit XML: one test case per aircraft and check, so CI shows which one failed."""
    failures = sum(not c.passed for c in verdict.checks)
    root = ET.Element("testsuites", name=suite, tests=str(len(verdict.checks)),
                      failures=str(failures))
    ts = ET.SubElement(root, "testsuite", name=suite, tests=str(len(verdict.checks)),
                       failures=str(failures), errors="0")
    for c in verdict.checks:
        case = ET.SubElement(ts, "testcase", classname=f"{suite}.{c.aircraft or 'team'}",
                             name=c.name)
        if not c.passed:
            fail = ET.SubElement(case, "failure", message=c.message, type=c.name)
            fail.text = c.message
        else:
            ET.SubElement(case, "system-out").text = c.message
    write_atomic(path, ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n")
