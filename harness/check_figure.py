"""check.png: planned vs flown paths over the map, and the arrival timeline with its tolerance."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from harness.verdict import Track, Verdict  # noqa: E402
from planner.figures import aircraft_color, draw_map  # noqa: E402
from salvo.atomic import save_figure  # noqa: E402
from salvo.planfile import Plan as PlanRecord  # noqa: E402


def write_check_figure(plan, record: PlanRecord, tracks: dict[str, Track], verdict: Verdict,
                       path: Path) -> Path:
    """Map with planned (dashed) and flown (solid, truth) paths; arrival times per aircraft.
    plan: the planner's plan (for its map); record: its plan-file record."""
    fig = plt.figure(figsize=(15, 7.5))
    grid = fig.add_gridspec(2, 2, width_ratios=[1.3, 1], height_ratios=[1.4, 1])
    ax = fig.add_subplot(grid[:, 0])
    zoom = fig.add_subplot(grid[0, 1])
    timeline = fig.add_subplot(grid[1, 1])
    for axis in (ax, zoom):
        draw_map(axis, plan.scenario)
        for i, ac in enumerate(record.aircraft):
            c = aircraft_color(i)
            axis.plot(ac.trajectory.x_m, ac.trajectory.y_m, ls="--", color=c, lw=1.2, alpha=0.8)
            flown = tracks.get(ac.id)
            if flown is not None and flown.truth is not None:
                keep = flown.truth.t_s >= 0
                axis.plot(flown.truth.x_m[keep], flown.truth.y_m[keep], color=c, lw=1.6,
                          label=f"{ac.id} flown")
            (ax0, ay0), (bx0, by0) = ac.target_edge.a_m, ac.target_edge.b_m
            axis.plot([ax0, bx0], [ay0, by0], color=c, lw=3.5, solid_capstyle="butt")
        axis.set_aspect("equal")
        axis.set_xlabel("east [m]")
        axis.set_ylabel("north [m]")
    minx, miny, maxx, maxy = plan.scenario.domain.bounds
    ax.set_xlim(minx, maxx)
    ax.set_ylim(miny, maxy)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"{plan.scenario.name}: planned (dashed) vs flown — "
                 f"{'PASSED' if verdict.passed else 'FAILED'}")
    cx, cy = np.asarray(plan.scenario.target.centroid.coords[0])
    half = 6 * plan.scenario.limits.min_turn_radius_m
    zoom.set_xlim(cx - half, cx + half)
    zoom.set_ylim(cy - half, cy + half)
    zoom.set_title("arrival at the target")
    _timeline(timeline, record, verdict)
    fig.tight_layout()
    out = save_figure(fig, path, dpi=100)
    plt.close(fig)
    return out


def _timeline(ax, record: PlanRecord, verdict: Verdict) -> None:
    planned = record.arrival_time_s
    tol = verdict.limits.spread_s
    arrived = [a for a in verdict.aircraft if a.arrived]
    centre = np.median([a.arrival_time_s for a in arrived]) if arrived else planned
    ax.axvspan(centre - tol / 2, centre + tol / 2, color="tab:green", alpha=0.15,
               label=f"±{tol / 2:.2f} s (spread limit {tol:.2f} s)")
    ax.axvline(planned, color="black", lw=1, ls=":", label=f"planned {planned:.2f} s")
    for i, a in enumerate(verdict.aircraft):
        c = "tab:red" if not a.arrived else "black"
        if a.arrived:
            ax.plot(a.arrival_time_s, i, "o", color=c, ms=8)
            ax.annotate(f"{a.lateness_s:+.3f} s, {a.position_error_m:.2f} m, "
                        f"{a.heading_error_deg:.1f}°", (a.arrival_time_s, i),
                        textcoords="offset points", xytext=(8, -3), fontsize=8)
        else:
            ax.annotate("did not arrive", (planned, i), color=c, fontsize=8)
    ax.set_yticks(range(len(verdict.aircraft)), [a.id for a in verdict.aircraft])
    ax.set_ylim(len(verdict.aircraft) - 0.4, -0.6)
    spread = "n/a" if verdict.arrival_spread_s is None else f"{verdict.arrival_spread_s:.3f} s"
    ax.set_title(f"arrival times (edge crossings), spread {spread}")
    ax.set_xlabel("time from release [s]")
    span = max(2 * tol, 3 * (verdict.arrival_spread_s or 0.0), 1.0)
    ax.set_xlim(centre - span, centre + span)
    ax.legend(loc="lower right", fontsize=7)
