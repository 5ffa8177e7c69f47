"""Seeded city-scale planning cases: 3 aircraft over the real Helsinki footprints.

Each case keeps helsinki_block's map (the in-repo OpenStreetMap footprints, ODbL,
© OpenStreetMap contributors; 3 m offset, the paper's small-UAS limits in metres) and draws a
16 m square target in open space and one start per aircraft (random position at least
`MIN_RANGE_M` from the target with room for an orbit, random heading), each aircraft heading
for its own edge along the inward normal. A draw the heuristic planner rejects (no corridor,
or none wide enough) is replaced by the next one, so every case is plannable.

    python bench/city_cases.py --cases 10 --seed 0 -o out/city   # writes city_NN.toml
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from shapely.geometry import Point, box

ROOT = Path(__file__).resolve().parents[1]
GEOJSON = ROOT / "scenarios" / "data" / "helsinki-center-buildings.geojson"
HALF_M = 350.0
TARGET_HALF_M = 8.0
MIN_RANGE_M = 150.0
BASE = {
    "units": "m",
    "building_offset": 3.0,
    "min_portal_width": 0.5,
    "origin": {"lat_deg": 60.1716, "lon_deg": 24.9445, "alt_m": 10.0},
    "domain": {"polygon": [[-HALF_M, -HALF_M], [HALF_M, -HALF_M], [HALF_M, HALF_M],
                           [-HALF_M, HALF_M]]},
    "limits": {"v_min": 3.0, "v_max": 9.0, "heading_rate_max_deg_s": 45.0,
               "gamma_max_deg_s2": 10.0, "accel_max": 1.5},
}


def _footprint_union():
    """The map's offset keep-outs, read through the scenario loader (helsinki_block's target
    and first start, which are valid, stand in for a case)."""
    from salvo.scenario import parse_scenario

    probe = _table("probe", (-35.0, -40.0), [((-250.0, -310.0), 0.0)])
    return parse_scenario(probe, base_dir=ROOT).keepout_union


def _table(name: str, centre, starts) -> dict:
    cx, cy = (round(float(c), 1) for c in centre)
    h = TARGET_HALF_M
    return {
        "name": name, **BASE,
        "target": {"polygon": [[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h],
                               [cx - h, cy + h]]},
        "keepouts": {"geojson": str(GEOJSON)},
        "aircraft": [{"id": f"A{k + 1}", "start": [round(x, 1), round(y, 1)],
                      "heading_deg": round(hd, 1), "speed": 9.0, "altitude": 40.0 + 10 * k,
                      "target_edge": k, "final_heading_deg": "inward"}
                     for k, ((x, y), hd) in enumerate(starts)],
    }


def city_cases(count: int = 10, *, seed: int = 0, aircraft: int = 3) -> list[dict]:
    """`count` plannable scenario tables (see the module docstring), reproducible by seed."""
    from planner.plan import plan_heuristic
    from salvo.errors import ScenarioError
    from salvo.scenario import parse_scenario

    if not 1 <= aircraft <= 4:
        raise ValueError("a square target has 4 edges: 1 to 4 aircraft")
    union = _footprint_union()
    radius = BASE["limits"]["v_max"] / math.radians(BASE["limits"]["heading_rate_max_deg_s"])
    rng = np.random.default_rng(seed)
    cases: list[dict] = []
    while len(cases) < count:
        centre = rng.uniform(-250.0, 250.0, size=2)
        if union.intersects(box(*(centre - 30.0), *(centre + 30.0))):
            continue
        starts = []
        while len(starts) < aircraft:
            p = rng.uniform(-HALF_M + 3 * radius, HALF_M - 3 * radius, size=2)
            if np.hypot(*(p - centre)) < MIN_RANGE_M or \
                    union.intersects(Point(*p).buffer(2.5 * radius)):
                continue
            starts.append((tuple(p), float(rng.uniform(0.0, 360.0))))
        table = _table(f"city_{len(cases):02d}", centre, starts)
        try:
            plan_heuristic(parse_scenario(table, base_dir=ROOT))
        except ScenarioError:
            continue
        cases.append(table)
    return cases


def to_toml(table: dict) -> str:
    """This generator's tables as TOML (strings, numbers, flat tables, arrays, [[aircraft]])."""
    lines = []
    for key, value in table.items():
        if not isinstance(value, dict | list):
            lines.append(f"{key} = {json.dumps(value)}")
    for key, value in table.items():
        if isinstance(value, dict):
            lines.append(f"\n[{key}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in value.items()]
    for item in table["aircraft"]:
        lines.append("\n[[aircraft]]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"


def write_cases(out_dir: Path, count: int = 10, *, seed: int = 0,
                aircraft: int = 3) -> list[Path]:
    """Write city_NN.toml files into out_dir; return their paths."""
    from salvo.atomic import write_atomic

    paths = []
    for table in city_cases(count, seed=seed, aircraft=aircraft):
        path = Path(out_dir) / f"{table['name']}.toml"
        write_atomic(path, to_toml(table))
        paths.append(path)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--aircraft", type=int, default=3)
    ap.add_argument("-o", "--out", type=Path, default=Path("out/city"))
    args = ap.parse_args()
    for path in write_cases(args.out, args.cases, seed=args.seed, aircraft=args.aircraft):
        print(path)


if __name__ == "__main__":
    main()
