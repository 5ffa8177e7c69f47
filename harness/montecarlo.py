"""Monte Carlo stage: many seeded closed-loop runs under random disturbances, and their figures.

The plan is made once; each run draws its wind direction, gusts, GPS noise and start skew from
its own seed (numpy SeedSequence spawned from the campaign seed), flies the plan in its own
simulator over its own UDP ports, and is judged like `salvo check`. Runs go to local processes
or to a Dask distributed cluster; a run's result depends only on its seed, so both give the
same figures.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from harness.closedloop import Conditions, RunConfig, conditions_dict
from salvo.atomic import save_figure
from salvo.cli_options import towards_rad
from salvo.planfile import Plan


@dataclass(frozen=True)
class Ranges:
    """What a campaign randomises: wind of fixed speed [m/s] from a uniform direction (or
    from `wind_from_deg`, compass, when given), gusts σ uniform in [0, gust_max] [m/s], GPS
    noise σ [m], per-aircraft start skew uniform in [0, skew_max] [s]."""

    wind_m_s: float = 0.0
    wind_from_deg: float | None = None
    gust_max_m_s: float = 0.0
    gps_noise_m: float = 0.0
    skew_max_s: float = 0.0


@dataclass(frozen=True)
class RunResult:
    """The figures of one run (JSON-ready)."""

    index: int
    seed: int
    passed: bool
    reason: str
    arrival_spread_s: float | None
    max_position_error_m: float | None
    max_heading_error_deg: float | None
    building_entries: int
    conditions: dict
    infrastructure_error: str | None = None


def conditions_for(index: int, campaign_seed: int, ranges: Ranges,
                   aircraft: list[str]) -> Conditions:
    """The disturbances of run `index` of a campaign (a pure function of its seed)."""
    seq = np.random.SeedSequence([campaign_seed, index])
    rng = np.random.default_rng(seq)
    direction = float(rng.uniform(-math.pi, math.pi))  # drawn always: same stream either way
    if ranges.wind_from_deg is not None:
        direction = towards_rad(ranges.wind_from_deg)
    gust = float(rng.uniform(0.0, ranges.gust_max_m_s))
    skews = {aid: float(rng.uniform(0.0, ranges.skew_max_s)) for aid in aircraft}
    run_seed = int(seq.generate_state(1)[0])
    return Conditions(wind_m_s=ranges.wind_m_s, wind_to_rad=direction, gust_sigma_m_s=gust,
                      gps_noise_m=ranges.gps_noise_m,
                      start_skew_s={k: v for k, v in skews.items() if v > 0}, seed=run_seed)


def run_log_name(index: int) -> str:
    """The folder of run `index`'s logs under the campaign's log folder."""
    return f"run{index:04d}"


def run_one(job: tuple) -> RunResult:
    """One run in a worker: (index, campaign seed, scenario path, plan record, ranges,
    config)."""
    from harness.closedloop import fly
    from salvo.errors import SalvoError
    from salvo.scenario import load_scenario

    index, campaign_seed, scenario_path, plan, ranges, config = job
    if config.log_dir is not None:
        config = replace(config, log_dir=str(Path(config.log_dir) / run_log_name(index)))
    scenario = load_scenario(scenario_path)
    cond = conditions_for(index, campaign_seed, ranges, [a.id for a in scenario.aircraft])
    cdict = conditions_dict(cond, scenario.units)
    del cdict["seed"]
    error = None
    for _attempt in range(3):  # a port another process grabbed first: try new ports
        try:
            v = fly(scenario, plan, conditions=cond, config=config).verdict
            break
        except SalvoError as exc:
            error = str(exc)
    else:
        return RunResult(index, cond.seed, False, f"infrastructure: {error}", None, None, None,
                         0, cdict, error)
    arrived = [a for a in v.aircraft if a.arrived]
    return RunResult(
        index, cond.seed, v.passed, v.reason, v.arrival_spread_s,
        max((a.position_error_m for a in arrived), default=None),
        max((a.heading_error_deg for a in arrived), default=None),
        v.building_entries, cdict)


@dataclass(frozen=True)
class Campaign:
    """All runs of a campaign and its summary figures."""

    runs: tuple[RunResult, ...]
    tolerance_s: float

    def summary(self) -> dict:
        spreads = np.array([r.arrival_spread_s for r in self.runs
                            if r.arrival_spread_s is not None])
        pos = np.array([r.max_position_error_m for r in self.runs
                        if r.max_position_error_m is not None])
        head = np.array([r.max_heading_error_deg for r in self.runs
                         if r.max_heading_error_deg is not None])

        def stats(a):
            if not len(a):
                return None
            return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
                    "max": float(a.max())}

        return {
            "runs": len(self.runs),
            "passed": sum(r.passed for r in self.runs),
            "failed": sum(not r.passed for r in self.runs),
            "not_arrived": sum(r.arrival_spread_s is None for r in self.runs),
            "infrastructure_errors": sum(r.infrastructure_error is not None for r in self.runs),
            "building_entries": sum(r.building_entries for r in self.runs),
            "arrival_spread_s": stats(spreads),
            "terminal_position_error_m": stats(pos),
            "terminal_heading_error_deg": stats(head),
            "tolerance_s": self.tolerance_s,
        }

    def to_dict(self) -> dict:
        return {"summary": self.summary(), "runs": [asdict(r) for r in self.runs]}


def run_campaign(scenario_path: str, plan: Plan, *, runs: int, seed: int, ranges: Ranges,
                 config: RunConfig, workers: int = 2, scheduler: str | None = None,
                 cluster=None, on_result: Callable[[RunResult], None] | None = None
                 ) -> Campaign:
    """Fly `runs` seeded runs; on local processes, or on a Dask cluster given by scheduler
    address (tcp://HOST:8786) or by a `distributed` cluster object."""
    jobs = [(i, seed, str(scenario_path), plan, ranges, config) for i in range(runs)]
    results: list[RunResult] = []
    if scheduler is not None or cluster is not None:
        from distributed import Client, as_completed

        with Client(scheduler if scheduler is not None else cluster) as client:
            futures = client.map(run_one, jobs, pure=False)
            for fut in as_completed(futures):
                results.append(fut.result())
                if on_result:
                    on_result(results[-1])
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(run_one, job) for job in jobs]
            for fut in as_completed(futures):
                results.append(fut.result())
                if on_result:
                    on_result(results[-1])
    results.sort(key=lambda r: r.index)
    return Campaign(tuple(results), config.limits.spread_s)


def write_histogram(campaign: Campaign, path) -> None:
    """montecarlo.png: histogram of arrival spreads with the tolerance, and terminal errors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = campaign.summary()
    spreads = [r.arrival_spread_s for r in campaign.runs if r.arrival_spread_s is not None]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    if spreads:
        ax.hist(spreads, bins=min(40, max(5, len(spreads) // 4)), color="tab:blue", alpha=0.8)
        ax.axvline(s["arrival_spread_s"]["p95"], color="tab:orange", ls="--",
                   label=f"p95 {s['arrival_spread_s']['p95']:.3f} s")
    ax.axvline(campaign.tolerance_s, color="tab:red", label=f"tolerance {campaign.tolerance_s} s")
    ax.set_xlabel("arrival spread [s]")
    ax.set_ylabel("runs")
    ax.set_title(f"{s['runs']} runs: {s['passed']} passed, {s['failed']} failed, "
                 f"{s['building_entries']} building entries")
    ax.legend()
    pos = [(r.max_position_error_m, r.max_heading_error_deg) for r in campaign.runs
           if r.max_position_error_m is not None]
    if pos:
        p = np.array(pos)
        ax2.scatter(p[:, 0], p[:, 1], s=10, alpha=0.6)
    ax2.set_xlabel("worst terminal position error [m]")
    ax2.set_ylabel("worst heading error [deg]")
    ax2.set_title("terminal errors per run")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)
