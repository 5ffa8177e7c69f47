"""Synthetic plan.json documents that follow docs/plan_schema.md exactly.

Each aircraft starts airborne at its start pose at t = 0, flies `turns` whole orbit turns on
the circle tangent to the start pose, then a piecewise path of lines and arcs ending on the
arrival point; the last line is stretched so every aircraft arrives at the common time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ORIGIN = {"lat_deg": -35.363261, "lon_deg": 149.16523, "alt_m": 584.0}
LIMITS = {"v_min_m_s": 3.048, "v_max_m_s": 9.144, "heading_rate_max_rad_s": 0.785,
          "gamma_max_rad_s2": 0.1745, "accel_max_m_s2": 1.524}


@dataclass(frozen=True)
class Craft:
    """One synthetic aircraft: start pose, orbit, and transit pieces.

    pieces: ("line", length_m, speed) or ("arc", radius_m, signed_angle_rad, speed); the
    final line's length is chosen by `synthetic_plan` to meet the common arrival time.
    """

    id: str
    start: tuple[float, float]
    heading: float
    altitude: float = 30.48
    turns: int = 1
    direction: str = "ccw"
    orbit_radius: float = 11.64
    orbit_speed: float = 9.144
    pieces: tuple = (("line", 40.0, 9.144), ("arc", 11.64, math.pi / 2, 9.144))
    final_speed: float = 9.144


def _pose_along(piece, x, y, h, s):
    kind = piece[0]
    if kind == "line":
        return x + s * math.cos(h), y + s * math.sin(h), h
    r, ang = piece[1], piece[2]
    sign = 1.0 if ang > 0 else -1.0
    cx, cy = x - sign * r * math.sin(h), y + sign * r * math.cos(h)
    dh = sign * s / r
    h2 = h + dh
    return cx + sign * r * math.sin(h2), cy - sign * r * math.cos(h2), h2


def _length(piece):
    return piece[1] if piece[0] == "line" else abs(piece[1] * piece[2])


def _craft(c: Craft, arrival_time: float, dt_max: float = 0.05) -> dict:
    sign = 1.0 if c.direction == "ccw" else -1.0
    orbit = ("arc", c.orbit_radius, sign * 2 * math.pi * c.turns, c.orbit_speed)
    pieces = ([orbit] if c.turns else []) + list(c.pieces)
    used = sum(_length(p) / p[-1] for p in pieces)
    final = ("line", (arrival_time - used) * c.final_speed, c.final_speed)
    assert final[1] > 1.0, f"{c.id}: arrival time too short for its path"
    pieces.append(final)
    # piece start poses and times
    starts, x, y, h, t = [], c.start[0], c.start[1], c.heading, 0.0
    for p in pieces:
        starts.append((t, x, y, h))
        x, y, h = _pose_along(p, x, y, h, _length(p))
        t += _length(p) / p[-1]
    n = math.ceil(arrival_time / dt_max)
    ts = np.linspace(0.0, arrival_time, n + 1)
    cols = {k: [] for k in ("x_m", "y_m", "heading_rad", "heading_rate_rad_s", "speed_m_s",
                            "phase")}
    for tk in ts:
        i = max(j for j, s in enumerate(starts) if s[0] <= tk + 1e-12)
        t0, x0, y0, h0 = starts[i]
        p = pieces[i]
        px, py, ph = _pose_along(p, x0, y0, h0, min((tk - t0) * p[-1], _length(p)))
        cols["x_m"].append(round(px, 6))
        cols["y_m"].append(round(py, 6))
        cols["heading_rad"].append(round(ph, 9))
        rate = 0.0 if p[0] == "line" else math.copysign(p[-1] / p[1], p[2])
        cols["heading_rate_rad_s"].append(round(rate, 9))
        cols["speed_m_s"].append(p[-1])
        cols["phase"].append(0 if (c.turns and i == 0) else 1)
    orbit_time = 2 * math.pi * c.orbit_radius * c.turns / c.orbit_speed
    cx = c.start[0] - sign * c.orbit_radius * math.sin(c.heading)
    cy = c.start[1] + sign * c.orbit_radius * math.cos(c.heading)
    n = len(ts)
    return {
        "id": c.id, "altitude_m": c.altitude,
        "start": {"x_m": c.start[0], "y_m": c.start[1], "heading_rad": c.heading,
                  "speed_m_s": c.orbit_speed},
        "target_edge": {"index": 0, "a_m": [0.0, 0.0], "b_m": [1.0, 0.0]},
        "arrival_point_m": [cols["x_m"][-1], cols["y_m"][-1]],
        "arrival_heading_rad": cols["heading_rad"][-1],
        "arrival_time_s": round(arrival_time, 9),
        "orbit": {"count": c.turns, "time_s": round(orbit_time, 9), "center_m": [cx, cy],
                  "radius_m": c.orbit_radius, "direction": c.direction,
                  "speed_m_s": c.orbit_speed},
        "transit": {"time_s": round(arrival_time - orbit_time, 9), "speed_m_s": c.final_speed},
        "trajectory": {"source": "seed", "t_s": [round(v, 9) for v in ts.tolist()],
                       "gamma_rad_s2": [0.0] * n, "accel_m_s2": [0.0] * n, **cols},
    }


def synthetic_plan(crafts: list[Craft] | None = None, *, arrival_time_s: float = 30.0) -> dict:
    """A schema-exact plan.json document (as a dict)."""
    crafts = crafts if crafts is not None else default_crafts()
    return {
        "schema": "salvo.plan", "version": 1, "stage": "seed",
        "arrival_time_s": arrival_time_s,
        "scenario": {"name": "synthetic", "path": "synthetic.toml", "units_in_file": "m",
                     "origin": dict(ORIGIN), "limits": dict(LIMITS),
                     "target_m": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]},
        "aircraft": [_craft(c, arrival_time_s) for c in crafts],
    }


def default_crafts() -> list[Craft]:
    """Three aircraft: ccw orbit, cw orbit with a speed change, and no orbit."""
    return [
        Craft("A1", (20.0, 20.0), 0.0, turns=1, direction="ccw"),
        Craft("A2", (60.0, 20.0), math.pi / 2, altitude=40.0, turns=2, direction="cw",
              pieces=(("line", 30.0, 7.0), ("arc", 15.0, -math.pi / 3, 7.0),
                      ("line", 20.0, 5.5)), final_speed=8.0),
        Craft("A3", (100.0, 20.0), math.pi, altitude=50.0, turns=0,
              pieces=(("arc", 12.0, 2.5, 9.0), ("line", 25.0, 9.0)), final_speed=6.0),
    ]
