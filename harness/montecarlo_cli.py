"""`salvo montecarlo SCENARIO --runs N`: seeded randomised closed-loop checks, local or Dask.

Exit codes: 0 the p95 arrival spread is within the tolerance and no run entered a building or
failed to arrive; 1 otherwise; 2 bad input or infrastructure failure.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from harness.check_cli import add_run_options, make_plan, run_config
from salvo import cli_options as opt


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario file (scenarios/*.toml)")
    parser.add_argument("--runs", type=opt.positive_int, required=True, metavar="N",
                        help="number of runs")
    add_run_options(parser)
    parser.add_argument("-o", "--out", type=Path, default=Path("out"),
                        help="output folder for montecarlo.json and montecarlo.png")
    parser.add_argument("--seed", type=opt.nonnegative_int, default=0,
                        help="campaign seed (integer >= 0, default 0)")
    opt.add_disturbance_options(parser, random_direction=True,
                                gusts_help="gust σ drawn uniformly up to this")
    parser.add_argument("--start-skew", type=opt.nonnegative, default=0.0, metavar="S",
                        help="per-aircraft clock skew drawn uniformly in [0, S] seconds")
    parser.add_argument("--workers", type=opt.positive_int, default=2, metavar="N",
                        help="local processes (default 2)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                        help="run on this Dask distributed scheduler instead")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from harness.montecarlo import Ranges, run_campaign, write_histogram
    from salvo.atomic import write_atomic
    from salvo.scenario import UNIT_TO_M, load_scenario

    scenario = load_scenario(args.scenario)
    scale = UNIT_TO_M[scenario.units]
    ranges = Ranges(wind_m_s=args.wind.speed_m_s(scale), wind_from_deg=args.wind.from_deg,
                    gust_max_m_s=args.gusts.si(scale), gps_noise_m=args.gps_noise.si(scale),
                    skew_max_s=args.start_skew)
    signing = None
    if args.signing_key is not None:
        from salvo.signing import load_signing_key

        signing = load_signing_key(args.signing_key)
    # each run keeps its logs in OUT/logs/runNNNN/ (on the worker's disk with --scheduler)
    config = run_config(args, signing, Path(args.out) / "logs", scale,
                        scenario.limits.min_turn_radius_m)
    _, _, record = make_plan(scenario, seed_only=args.seed_only, margin=args.margin,
                             autopilot=args.autopilot)
    console = Console(stderr=True)
    with Progress(TextColumn("runs"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[failed]} failed"), console=console) as bar:
        task = bar.add_task("runs", total=args.runs, failed=0)
        failed = 0

        def tick(result):
            nonlocal failed
            failed += not result.passed
            bar.update(task, advance=1, failed=failed)

        campaign = run_campaign(args.scenario, record, runs=args.runs, seed=args.seed,
                                ranges=ranges, config=config, workers=args.workers,
                                scheduler=args.scheduler, on_result=tick)
    out = Path(args.out)
    write_atomic(out / "montecarlo.json", json.dumps(campaign.to_dict(), indent=1,
                                                     sort_keys=True) + "\n")
    out.mkdir(parents=True, exist_ok=True)
    write_histogram(campaign, out / "montecarlo.png")
    s = campaign.summary()
    sp = s["arrival_spread_s"]
    print(f"{s['runs']} runs: {s['passed']} passed, {s['failed']} failed, "
          f"{s['not_arrived']} without a full arrival, {s['building_entries']} building entries")
    if sp:
        print(f"arrival spread: median {sp['median']:.3f} s, p95 {sp['p95']:.3f} s, "
              f"max {sp['max']:.3f} s (tolerance {args.tolerance:g} s)")
    for key, unit in (("terminal_position_error_m", "m"), ("terminal_heading_error_deg", "deg")):
        if s[key]:
            print(f"{key}: median {s[key]['median']:.2f} {unit}, p95 {s[key]['p95']:.2f} "
                  f"{unit}, max {s[key]['max']:.2f} {unit}")
    ok = sp is not None and sp["p95"] <= args.tolerance and s["building_entries"] == 0 \
        and s["not_arrived"] == 0
    return 0 if ok else 1
