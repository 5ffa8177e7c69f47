"""Small synthetic scenarios (metres) for planner tests."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_strike.toml"
HELSINKI = ROOT / "scenarios" / "helsinki_block.toml"


def open_scenario(*, target, aircraft, keepouts=(), domain=None, v=(3.0, 10.0),
                  rate_deg_s=45.0, offset=0.0) -> dict:
    """A scenario table in metres with the paper's γ and a limits."""
    return {
        "units": "m",
        "building_offset": offset,
        "origin": {"lat_deg": 60.17, "lon_deg": 24.94, "alt_m": 10.0},
        "domain": {"polygon": domain or [[-100, -100], [300, -100], [300, 300], [-100, 300]]},
        "target": {"polygon": target},
        "keepouts": {"polygons": [list(map(list, k)) for k in keepouts]},
        "limits": {"v_min": v[0], "v_max": v[1], "heading_rate_max_deg_s": rate_deg_s,
                   "gamma_max_deg_s2": 10.0, "accel_max": 1.5},
        "aircraft": aircraft,
    }


def craft(ident, start, heading, edge, *, speed=10.0, final="inward", altitude=30.0) -> dict:
    return {"id": ident, "start": list(start), "heading_deg": heading, "speed": speed,
            "altitude": altitude, "target_edge": edge, "final_heading_deg": final}
