"""`salvo check SCENARIO`: plan, fly in the simulator over MAVLink/UDP, judge the arrival.

Exit codes: 0 every check holds; 1 a check failed (the one-line reason names the aircraft, the
figure and the limit); 2 bad input or infrastructure failure.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from salvo import cli_options as opt
from salvo.errors import SalvoError

#: timing margin a closed-loop check plans with (fraction of the longest transit)
DEFAULT_MARGIN = 0.3
#: the arrival position limit on the ArduPlane model, as a fraction of the plan's tightest
#: turn radius R (never below the ideal model's limit): ArduPlane's L1 (its distance 0.75 R,
#: `salvo.airframe`) cuts the plan's last turn by metres — 3.2–4.8 m calm on sitl_strike
#: (R = 105 m: limit 7.9 m); paper_strike and helsinki_block miss by under 0.5 m
ARDUPLANE_POSITION_ERROR_PER_R = 0.075


class CheckOptionError(SalvoError):
    """A malformed `salvo check` / `salvo montecarlo` option."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario file (scenarios/*.toml)")
    add_run_options(parser)
    parser.add_argument("-o", "--out", type=Path, default=Path("out"),
                        help="output folder for plan.json, report.json, check.png")
    parser.add_argument("--junit", type=Path, default=None, metavar="FILE",
                        help="also write a JUnit XML file (one test case per aircraft, check)")
    parser.add_argument("--start-skew", action="append", default=[], metavar="ID=S",
                        help="aircraft ID's clock (so its release) is S seconds late; "
                             "repeatable")
    opt.add_disturbance_options(parser, random_direction=False)
    parser.add_argument("--seed", type=opt.nonnegative_int, default=0,
                        help="disturbance seed (integer >= 0, default 0)")


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """Options shared by `check` and `montecarlo`."""
    parser.add_argument("--mode", choices=("mission", "stream"), default="mission",
                        help="timed waypoint missions (default) or guided setpoint streams")
    opt.add_autopilot_option(parser)
    parser.add_argument("--tolerance", type=opt.positive, default=0.5, metavar="S",
                        help="largest allowed arrival spread [s] (default 0.5)")
    parser.add_argument("--position-tolerance", type=opt.positive, default=None, metavar="L",
                        help="largest allowed distance of an arrival from its planned point, "
                             "in the scenario's units (default 1.5 m, with --autopilot "
                             f"arduplane at least {ARDUPLANE_POSITION_ERROR_PER_R:g} x the "
                             "plan's turn radius: ArduPlane's L1 does not fly the plan's last "
                             "turn to the metre)")
    parser.add_argument("--speedup", type=opt.positive, default=40.0, metavar="K",
                        help="simulator acceleration, sim seconds per wall second (default "
                             "40)")
    parser.add_argument("--seed-only", action="store_true",
                        help="fly the heuristic (Dubins seed) plan instead of the optimal one")
    parser.add_argument("--margin", type=opt.fraction, default=DEFAULT_MARGIN, metavar="F",
                        help="timing margin of the plan: arrival later by this fraction of "
                             "the longest transit, so even the lead has speed in hand against "
                             f"wind (default {DEFAULT_MARGIN:g})")
    parser.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                        help="MAVLink 2 signing key (32 bytes, 64 hex chars or a passphrase)")
    parser.add_argument("--link-loss", type=opt.probability, default=0.0, metavar="P",
                        help="drop this fraction of datagrams on every link, each way "
                             "(seeded relay, salvo linkem)")
    parser.add_argument("--no-logs", action="store_true",
                        help="do not keep the per-aircraft ground tlogs and truth CSVs "
                             "(OUT/logs/)")


def parse_skews(items: list[str], ids: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        ident, sep, value = item.partition("=")
        try:
            seconds = float(value)
        except ValueError:
            seconds = math.nan
        if not sep or not math.isfinite(seconds):
            raise CheckOptionError(f"--start-skew: expected ID=SECONDS, got {item!r}")
        if ident not in ids:
            raise CheckOptionError(f"--start-skew: no aircraft {ident!r} (have "
                                   f"{', '.join(ids)})")
        out[ident] = seconds
    return out


def run_config(args: argparse.Namespace, signing_key: bytes | None,
               log_dir: Path | None = None, scale: float = 1.0, turn_radius_m: float = 0.0):
    """The RunConfig of the shared run options, validated (`log_dir` unless --no-logs;
    `scale` metres per scenario unit; `turn_radius_m` the plan's tightest turn)."""
    from harness.closedloop import RunConfig
    from harness.verdict import Limits

    position = getattr(args, "position_tolerance", None)
    if position is not None:
        position *= scale
    elif args.autopilot == "arduplane":
        position = max(Limits().position_error_m,
                       ARDUPLANE_POSITION_ERROR_PER_R * turn_radius_m)
    else:
        position = Limits().position_error_m
    return RunConfig(mode=args.mode, speedup=args.speedup,
                     limits=Limits(spread_s=args.tolerance, position_error_m=position),
                     signing_key=signing_key,
                     link_loss=args.link_loss, autopilot=args.autopilot,
                     log_dir=None if args.no_logs or log_dir is None else str(log_dir))


def make_plan(scenario, *, seed_only: bool, margin: float,
              autopilot: str = opt.DEFAULT_AUTOPILOT):
    """The plan to fly (optimal unless seed_only; the seed plan with its status when the
    optimal stage fails), its plan.json document and the plan-file record read from it. On
    the ArduPlane model the plan keeps to the speeds ArduPlane holds
    (`Scenario.held_by_arduplane`)."""
    from planner.plan import plan
    from planner.planjson import plan_to_dict
    from salvo.planfile import parse_plan

    if not 0.0 <= margin <= 1.0:
        raise CheckOptionError(f"--margin: expected a fraction in [0, 1], got {margin:g}")
    if autopilot == "arduplane":
        scenario = scenario.held_by_arduplane()
    result = plan(scenario, optimal=not seed_only, fallback="seed", margin=margin)
    doc = plan_to_dict(result)
    return result, doc, parse_plan(doc, source=scenario.path)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from harness.closedloop import Conditions, fly
    from harness.verdict import write_junit, write_report
    from salvo.atomic import write_atomic
    from salvo.planfile import dumps_plan_doc
    from salvo.scenario import UNIT_TO_M, load_scenario

    scenario = load_scenario(args.scenario)
    scale = UNIT_TO_M[scenario.units]
    skews = parse_skews(args.start_skew, [a.id for a in scenario.aircraft])
    signing = None
    if args.signing_key is not None:
        from salvo.signing import load_signing_key

        signing = load_signing_key(args.signing_key)
    console = Console(stderr=True)
    plan, doc, record = make_plan(scenario, seed_only=args.seed_only, margin=args.margin,
                                  autopilot=args.autopilot)
    out = Path(args.out)
    write_atomic(out / "plan.json", dumps_plan_doc(doc))
    if plan.status != "ok":
        console.print(f"[yellow]warning:[/] {plan.status}")
    conditions = Conditions(wind_m_s=args.wind.speed_m_s(scale),
                            wind_to_rad=args.wind.towards_rad,
                            gust_sigma_m_s=args.gusts.si(scale),
                            gps_noise_m=args.gps_noise.si(scale), start_skew_s=skews,
                            seed=args.seed)
    config = run_config(args, signing, out / "logs", scale, scenario.limits.min_turn_radius_m)
    with _Progress(console, record) as progress:
        flown = fly(scenario, record, conditions=conditions, config=config, progress=progress)
    verdict = flown.verdict
    write_report(verdict, out / "report.json")
    if args.junit is not None:
        write_junit(verdict, args.junit)
    from harness.check_figure import write_check_figure

    write_check_figure(plan, record, flown.tracks, verdict, out / "check.png")
    if config.log_dir is not None:
        console.print(f"logs: {config.log_dir}/ (ID.tlog: mavlogdump.py or MAVExplorer; "
                      "ID.truth.csv)")
    print(summary_table(verdict))
    print(("PASSED: " if verdict.passed else "FAILED: ") + verdict.reason
          + f"  ({plan.stage} plan, {args.mode} mode, {flown.wall_s:.1f} s wall)")
    return 0 if verdict.passed else 1


def summary_table(verdict) -> str:
    rows = [("aircraft", "arrived [s]", "late [s]", "pos err [m]", "head err [deg]",
             "min clearance [m]")]
    for a in verdict.aircraft:
        rows.append((a.id, "-" if not a.arrived else f"{a.arrival_time_s:.3f}",
                     "-" if not a.arrived else f"{a.lateness_s:+.3f}",
                     "-" if not a.arrived else f"{a.position_error_m:.2f}",
                     "-" if not a.arrived else f"{a.heading_error_deg:.1f}",
                     "-" if a.min_footprint_clearance_m is None
                     else f"{a.min_footprint_clearance_m:.2f}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True))
                     for r in rows)


class _Progress:
    """Live progress per aircraft: time flown and distance left to its arrival point."""

    def __init__(self, console, plan):
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self._arrival = plan.arrival_time_s
        self._progress = Progress(TextColumn("{task.description}"), BarColumn(),
                                  TextColumn("{task.fields[left]}"), TimeElapsedColumn(),
                                  console=console, transient=True)
        self._tasks = {a.id: self._progress.add_task(a.id, total=self._arrival, left="")
                       for a in plan.aircraft}

    def __enter__(self):
        self._progress.start()
        return self

    def __exit__(self, *exc):
        self._progress.stop()

    def __call__(self, t_s: float, distance_m: dict) -> None:
        for aid, task in self._tasks.items():
            left = distance_m.get(aid)
            self._progress.update(task, completed=min(max(t_s, 0.0), self._arrival),
                                  left="" if left is None else f"{left:6.1f} m to go")
