"""Generated scenarios for benchmarks and scale tests: a seeded random city around a target."""

from __future__ import annotations

import math

import numpy as np
from shapely.geometry import Point, Polygon, box
from shapely.strtree import STRtree


def random_city(*, keepouts: int = 500, aircraft: int = 10, seed: int = 0,
                size_m: float = 2000.0) -> dict:
    """A scenario table (units m): `keepouts` random rectangular buildings in a square
    domain of side size_m, a regular polygon target with one edge per aircraft at the centre,
    and aircraft starting on a ring near the edge of the domain, each heading for its edge."""
    rng = np.random.default_rng(seed)
    half = size_m / 2
    n_edges = max(aircraft, 3)
    target_r = 30.0
    target = [[target_r * math.cos(2 * math.pi * k / n_edges),
               target_r * math.sin(2 * math.pi * k / n_edges)] for k in range(n_edges)]
    starts = []
    for k in range(aircraft):
        ang = 2 * math.pi * (k + 0.5) / aircraft
        r = 0.85 * half
        starts.append((r * math.cos(ang), r * math.sin(ang), math.degrees(ang) + 90.0))
    keep_clear = [Point(0, 0).buffer(target_r + 60.0)] + \
        [Point(x, y).buffer(45.0) for x, y, _ in starts]
    placed: list[Polygon] = []
    tree_items: list[Polygon] = []
    tree = None
    attempts = 0
    while len(placed) < keepouts and attempts < 50 * keepouts:
        attempts += 1
        w, h = rng.uniform(10.0, 40.0, size=2)
        x, y = rng.uniform(-half + 5, half - 5 - w), rng.uniform(-half + 5, half - 5 - h)
        b = box(x, y, x + w, y + h)
        grown = b.buffer(12.0)
        if any(grown.intersects(c) for c in keep_clear):
            continue
        if tree is not None and len(tree.query(grown, predicate="intersects")):
            continue
        near_new = [p for p in placed[len(tree_items):] if grown.intersects(p)]
        if near_new:
            continue
        placed.append(b)
        if len(placed) - len(tree_items) >= 32:
            tree_items = list(placed)
            tree = STRtree(tree_items)
    return {
        "name": f"random_city_{keepouts}x{aircraft}_seed{seed}",
        "units": "m",
        "building_offset": 3.0,
        "origin": {"lat_deg": 60.17, "lon_deg": 24.94, "alt_m": 10.0},
        "domain": {"polygon": [[-half, -half], [half, -half], [half, half], [-half, half]]},
        "target": {"polygon": target},
        "keepouts": {"polygons": [[list(map(float, c)) for c in p.exterior.coords[:-1]]
                                  for p in placed]},
        "limits": {"v_min": 3.0, "v_max": 9.0, "heading_rate_max_deg_s": 45.0,
                   "gamma_max_deg_s2": 10.0, "accel_max": 1.5},
        "aircraft": [{"id": f"A{k + 1}", "start": [x, y], "heading_deg": hd % 360,
                      "speed": 9.0, "altitude": 30.0 + 5 * k, "target_edge": k,
                      "final_heading_deg": "inward"}
                     for k, (x, y, hd) in enumerate(starts)],
    }
