"""Benchmark: heuristic planner per-stage medians (mesh, corridor, seed, schedule, trajectory).

Scenarios: paper_strike, helsinki_block and a generated city of 500 keep-outs × 10 aircraft.
Targets on the 2-core reference machine: paper_strike ≤ 20 ms; 500 × 10 ≤ 1 s.
Run: python bench/plan_heuristic.py [--runs N]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from planner.plan import plan_heuristic
from salvo.scenario import load_scenario, parse_scenario
from salvo.synthetic import random_city

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("mesh", "corridor", "seed", "schedule", "trajectory")
TARGETS_MS = {"paper_strike": 20.0, "random_city_500x10": 1000.0}


def measure(name: str, scenario, runs: int) -> dict:
    plan_heuristic(scenario)  # warm-up: imports, caches
    totals, stages = [], {s: [] for s in STAGES}
    for _ in range(runs):
        t0 = time.perf_counter()
        plan = plan_heuristic(scenario)
        totals.append(time.perf_counter() - t0)
        for s in STAGES:
            stages[s].append(plan.timings_s.get(s, 0.0))
    return {"name": name, "total_ms": 1e3 * statistics.median(totals),
            **{s: 1e3 * statistics.median(v) for s, v in stages.items()},
            "aircraft": len(scenario.aircraft), "keepouts": len(scenario.keepouts),
            "triangles": len(plan.mesh.triangles)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    args = parser.parse_args()
    cases = [
        ("paper_strike", load_scenario(ROOT / "scenarios" / "paper_strike.toml")),
        ("helsinki_block", load_scenario(ROOT / "scenarios" / "helsinki_block.toml")),
        ("random_city_500x10", parse_scenario(random_city(keepouts=500, aircraft=10, seed=0))),
    ]
    header = f"{'scenario':20s} {'kept':>5s} {'ac':>3s} {'tris':>6s} " + \
        " ".join(f"{s:>10s}" for s in STAGES) + f" {'total ms':>9s} {'target':>8s}"
    print(f"median of {args.runs} runs after a warm-up, milliseconds")
    print(header)
    baseline = None
    for name, sc in cases:
        r = measure(name, sc, args.runs)
        baseline = baseline or r["total_ms"]
        target = TARGETS_MS.get(name)
        verdict = "" if target is None else (f"<= {target:g}" if r["total_ms"] <= target
                                             else f"MISSED {target:g}")
        print(f"{name:20s} {r['keepouts']:5d} {r['aircraft']:3d} {r['triangles']:6d} "
              + " ".join(f"{r[s]:10.2f}" for s in STAGES)
              + f" {r['total_ms']:9.2f} {verdict:>8s}  ({r['total_ms'] / baseline:.1f}x "
                "paper_strike)")


if __name__ == "__main__":
    main()
