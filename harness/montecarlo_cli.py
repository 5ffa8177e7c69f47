"""`salvo montecarlo SCENARIO --runs N`: seeded randomised closed-loop checks, local or Dask.

Exit codes: 0 the p95 arrival spread is within the tolerance and no run entered a building or
failed to arrive; 1 otherwise; 2 bad input or infrastructure failure.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from harness.check_cli import CheckOptionError, add_run_options, make_plan, run_config


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario file (scenarios/*.toml)")
    parser.add_argument("--runs", type=int, required=True, help="number of runs")
    add_run_options(parser)
    parser.add_argument("-o", "--out", type=Path, default=Path("out"),
                        help="output folder for montecarlo.json and montecarlo.png")
    parser.add_argument("--seed", type=int, default=0, help="campaign seed")
    parser.add_argument("--wind", type=float, default=0.0, metavar="SPEED",
                        help="wind speed in the scenario's units per second, random direction")
    parser.add_argument("--gusts", type=float, default=0.0, metavar="SIGMA_MAX",
                        help="gust σ drawn uniformly up to this, scenario units per second")
    parser.add_argument("--gps-noise", type=float, default=0.0, metavar="M",
                        help="GPS position noise σ [m]")
    parser.add_argument("--start-skew", type=float, default=0.0, metavar="S",
                        help="per-aircraft clock skew drawn uniformly in [0, S] seconds")
    parser.add_argument("--workers", type=int, default=2, help="local processes (default 2)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                        help="run on this Dask distributed scheduler instead")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from harness.montecarlo import Ranges, run_campaign, write_histogram
    from salvo.atomic import write_atomic
    from salvo.scenario import UNIT_TO_M, load_scenario

    if args.runs < 1:
        raise CheckOptionError(f"--runs: must be at least 1, got {args.runs}")
    if args.workers < 1:
        raise CheckOptionError(f"--workers: must be at least 1, got {args.workers}")
    scenario = load_scenario(args.scenario)
    scale = UNIT_TO_M[scenario.units]
    ranges = Ranges(wind_m_s=args.wind * scale, gust_max_m_s=args.gusts * scale,
                    gps_noise_m=args.gps_noise, skew_max_s=args.start_skew)
    signing = None
    if args.signing_key is not None:
        from salvo.signing import load_signing_key

        signing = load_signing_key(args.signing_key)
    # each run keeps its logs in OUT/logs/runNNNN/ (on the worker's disk with --scheduler)
    config = run_config(args, signing, Path(args.out) / "logs")
    _, _, record = make_plan(scenario, seed_only=args.seed_only, margin=args.margin)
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
