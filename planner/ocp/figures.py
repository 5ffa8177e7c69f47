"""Figures of an optimal plan like the paper's: paths over the map with the orbits, control
profiles (γ, a) and state profiles (v, θ, θ̇) against time since the common release."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from salvo.atomic import save_figure

#: the figures of an optimal plan, each its own PNG
NAMES = ("paths", "controls", "states")
#: rows of the profile figures: (trajectory field, axis label, shown in degrees)
_PROFILES = {"controls": (("gamma_rad_s2", "γ [deg/s²]", True),
                          ("accel_m_s2", "a [m/s²]", False)),
             "states": (("speed_m_s", "v [m/s]", False), ("heading_rad", "θ [deg]", True),
                        ("heading_rate_rad_s", "θ̇ [deg/s]", True))}


def write_figure(plan, out_dir, name: str) -> Path:
    """Write one of NAMES as out_dir/<name>.png (a bare matplotlib Figure on the Agg canvas:
    no pyplot)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return _save(_paths(plan) if name == "paths" else _profiles(plan, _PROFILES[name]),
                 out / f"{name}.png")


def _paths(plan):
    """The optimal paths over the map, orbits dashed."""
    from matplotlib.figure import Figure

    from planner.figures import aircraft_color, draw_map

    sc = plan.scenario
    fig = Figure(figsize=(8, 8))
    ax = fig.subplots()
    draw_map(ax, sc)
    for i, ap in enumerate(plan.aircraft):
        tr = ap.trajectory
        c = aircraft_color(i)
        ax.plot(tr.x_m[tr.phase > 0], tr.y_m[tr.phase > 0], lw=1.5, color=c,
                label=f"{ap.aircraft.id} ({tr.t_s[-1]:.2f} s)")
        if np.any(tr.phase == 0):
            ax.plot(tr.x_m[tr.phase == 0], tr.y_m[tr.phase == 0], "--", lw=1, color=c)
    minx, miny, maxx, maxy = sc.domain.bounds
    ax.set_xlim(minx, maxx)
    ax.set_ylim(miny, maxy)
    ax.set_aspect("equal")
    ax.set(xlabel="x east [m]", ylabel="y north [m]", title=f"{sc.name}: optimal paths")
    # fixed legend places (here and above the profiles): matplotlib's "best" tests every
    # vertex of every line (on a city plan 1.7 s of these three figures' 3.2 s)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.07, top=0.95)
    return fig


def _profiles(plan, rows):
    """Profiles against time since the common release, one axis per row, shared time."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 2.6 * len(rows)))
    axs = fig.subplots(len(rows), 1, sharex=True)
    for axis, (field, label, degrees) in zip(axs, rows, strict=True):
        for ap in plan.aircraft:
            tr = ap.trajectory
            y = getattr(tr, field)
            axis.plot(tr.t_s, np.degrees(y) if degrees else y, lw=1, label=ap.aircraft.id)
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    axs[0].legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), fontsize=8,
                  frameon=False, ncols=min(len(plan.aircraft), 10), borderaxespad=0.2)
    axs[-1].set_xlabel("t since release [s]")
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.55 / fig.get_figheight(),
                        top=1.0 - 0.3 / fig.get_figheight(), hspace=0.08)
    return fig


def _save(fig, path: Path) -> Path:
    """Fixed margins (set by the caller), not tight_layout: that draws every figure twice."""
    return save_figure(fig, path, dpi=110)


