"""`salvo plan SCENARIO [-o DIR]`: plan.json, plan.png and the paper's table.

plan.json is written first; the figures come after it, drawn by planner.render's workers
(forked before the scenario is loaded, so their matplotlib import overlaps loading and
planning it). `--seed-only` imports neither CasADi nor, with `--no-figures`, matplotlib."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from salvo import cli_options as opt

#: `salvo` may exit without the interpreter's teardown after `run` (harness.cli.console):
#: it has written its files atomically and waited for every process it forked
QUICK_EXIT = True


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario file (scenarios/*.toml)")
    parser.add_argument("-o", "--out", type=Path, default=Path("out"),
                        help="output folder (default: out)")
    parser.add_argument("--seed-only", action="store_true",
                        help="keep the heuristic (Dubins seed) plan; skip optimal control")
    parser.add_argument("--fallback", choices=("none", "seed"), default="none",
                        help="if optimal control fails: 'seed' writes the heuristic plan")
    parser.add_argument("--time-limit", type=opt.positive, default=None, metavar="S",
                        help="wall-time bound on the optimal-control solve [s]")
    parser.add_argument("--margin", type=opt.fraction, default=0.0, metavar="F",
                        help="timing margin: arrival later by this fraction of the longest "
                             "transit, so every aircraft has speed in hand (default 0)")
    parser.add_argument("--no-figures", "--no-figure", dest="no_figures", action="store_true",
                        help="write plan.json only: no plan.png, paths.png, controls.png, "
                             "states.png")


def seed_table(plan) -> str:
    """The paper's first table: seed time, orbits, orbit time, transit time, arrival [s]."""
    rows = [("aircraft", "seed [s]", "orbits", "orbit [s]", "orbit v [m/s]", "transit [s]",
             "arrival [s]")]
    for ap in plan.aircraft:
        o = ap.slot.orbit
        rows.append((ap.aircraft.id, f"{ap.seed.time_s:.2f}", str(o.count), f"{o.time_s:.2f}",
                     f"{o.speed_m_s:.2f}" if o.count else "-", f"{ap.slot.transit_time_s:.2f}",
                     f"{ap.slot.arrival_time_s:.2f}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True))
                     for r in rows)


def clearance_table(plan) -> str:
    """Each planned path's closest approach to a footprint against the tracking margin, and a
    warning line per aircraft that does not keep it (planner.clearance)."""
    from planner.clearance import clearances

    found = clearances(plan)
    margin = plan.scenario.tracking_margin_m
    cells = ", ".join(f"{c.aircraft_id} {'-' if c.footprint_m is None else f'{c.footprint_m:.2f}'}"
                      for c in found)
    lines = [f"closest to a footprint [m] (tracking margin {margin:.2f} m): {cells}"]
    return "\n".join(lines + [f"warning: {c.warning()}" for c in found if not c.held])


def run(args: argparse.Namespace) -> int:
    from planner.render import Renderer

    jobs = () if args.no_figures else ("plan",) if args.seed_only else ("plan", "optimal")
    with Renderer(jobs) as renderer:  # forked first: it imports while the scenario loads
        from salvo.scenario import load_scenario

        scenario = load_scenario(args.scenario)
        for warning in scenario.warnings:
            print(f"warning: {warning}")
        renderer.share(scenario)

        from planner.plan import plan
        from planner.planjson import dumps_plan
        from salvo.atomic import write_atomic

        result = plan(scenario, optimal=not args.seed_only, time_limit_s=args.time_limit,
                      fallback=args.fallback, margin=args.margin,
                      on_mesh=renderer.preview)
        out = Path(args.out)
        renderer.start(result, out)
        write_atomic(out / "plan.json", dumps_plan(result))
        print(seed_table(result))
        if result.stage == "optimal":
            from planner import ocp

            print()
            print(ocp.table(result))
        print()
        print(clearance_table(result))
        sys.stdout.flush()
        written = [out / "plan.json", *renderer.finish()]
    print(f"{result.stage} plan, common arrival {result.arrival_time_s:.3f} s; wrote "
          + ", ".join(str(p) for p in written))
    return 0
