"""Plan figure: the map as in the paper's figures — mesh, keep-outs with their offsets,
corridors, seeds with turn circles, orbits, starts, the target and each arrival edge."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.mesh import Mesh
from planner.planrecord import Plan
from salvo.atomic import save_pixels
from salvo.scenario import Scenario

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
          "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


def aircraft_color(i: int) -> str:
    return COLORS[i % len(COLORS)]


def draw_map(ax, scenario: Scenario, mesh: Mesh | None = None, *, window=None) -> None:
    """Domain, mesh (if given), offset keep-outs over raw footprints, target.

    Keep-outs and footprints go in as one PolyCollection each (a city map has hundreds).
    window: (x0, y0, x1, y1) [m] the axes will show, if only part of the map: what lies
    wholly outside it (with a margin of 2 % for line widths) is left out, as it would draw
    no pixel (the zoom on a city target: a tenth of the map)."""
    from matplotlib.collections import PolyCollection

    sc = scenario
    ax.plot(*sc.domain.exterior.xy, color="black", lw=0.8)
    if mesh is not None:
        v, tri = mesh.vertices, mesh.triangles
        if window is not None:
            corners = v[tri]
            tri = tri[_in_window(window, corners.min(axis=1), corners.max(axis=1))]
        ax.triplot(v[:, 0], v[:, 1], tri, lw=0.25, color="0.75", zorder=1)
    rings = [np.asarray(ring.exterior.coords) for poly in sc.keepouts
             for ring in getattr(poly, "geoms", [poly])]
    feet = [np.asarray(p.exterior.coords) for p in sc.footprints]
    if window is not None:
        rings, feet = (_rings_in_window(window, r) for r in (rings, feet))
    ax.add_collection(PolyCollection(rings, facecolors="0.55", alpha=0.45, linewidths=0,
                                     zorder=2))
    ax.add_collection(PolyCollection(feet, facecolors="0.25", linewidths=0, zorder=3))
    ax.fill(*sc.target.exterior.xy, color="gold", alpha=0.6, zorder=3, label="target")


def _in_window(window, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) bool: boxes lo–hi (N, 2) [m] that overlap window (x0, y0, x1, y1) grown by 2 %."""
    x0, y0, x1, y1 = window
    grow = 0.02 * np.array([x1 - x0, y1 - y0])
    return np.all((lo <= np.array([x1, y1]) + grow) & (hi >= np.array([x0, y0]) - grow), axis=1)


def _rings_in_window(window, rings: list[np.ndarray]) -> list[np.ndarray]:
    """The rings (each (·, 2) [m]) whose box overlaps window (see `_in_window`)."""
    if not rings:
        return rings
    keep = _in_window(window, np.array([r.min(axis=0) for r in rings]),
                      np.array([r.max(axis=0) for r in rings]))
    return [r for r, ok in zip(rings, keep, strict=True) if ok]


def draw_plan(ax, plan: Plan) -> None:
    """Corridors, seed paths, orbits, starts and arrival headings, one colour per aircraft.

    Circles go in as collections the axes' limits ignore (they are set by the caller): an
    added patch updates them by its Bézier extrema, 45 ms of paper_strike's plan figure."""
    from matplotlib.collections import PatchCollection, PolyCollection
    from matplotlib.patches import Circle

    def circles(centres_radii, **style):
        ax.add_collection(PatchCollection([Circle(c, r) for c, r in centres_radii],
                                          facecolors="none", **style), autolim=False)

    for i, ap in enumerate(plan.aircraft):
        c = aircraft_color(i)
        ax.add_collection(PolyCollection(list(ap.corridor.coords_m), facecolors=c, alpha=0.12,
                                         linewidths=0, zorder=4))
        a, orbit = ap.aircraft, ap.slot.orbit
        if orbit.count:
            circles([(orbit.center_m, orbit.radius_m)], edgecolors=c, linestyles="--",
                    linewidths=1.0, zorder=5)
        poses, _ = ap.seed.sample()
        ax.plot(poses[:, 0], poses[:, 1], color=c, lw=1.8, zorder=6,
                label=f"{a.id}: {ap.seed.time_s:.2f} s seed, {orbit.count} orbit(s)")
        turns = []
        for seg in ap.seed.segments:
            if seg.kind == "arc":
                x, y, h = seg.start_m[0], seg.start_m[1], seg.start_heading_rad
                r = 1.0 / abs(seg.curvature_1_m)
                sign = math.copysign(1.0, seg.curvature_1_m)
                turns.append(((x - sign * r * math.sin(h), y + sign * r * math.cos(h)), r))
        circles(turns, edgecolors=c, linewidths=0.4, alpha=0.6, zorder=5)
        (ex0, ey0), (ex1, ey1) = a.edge_m
        ax.plot([ex0, ex1], [ey0, ey1], color=c, lw=3.5, zorder=7, solid_capstyle="butt")
        ax.plot(*a.start_m, marker="o", color=c, ms=6, zorder=8, mec="black")
        px, py = a.arrival_point_m
        ax.annotate("", xy=(px, py), xytext=(px - 6 * math.cos(a.final_heading_rad),
                                             py - 6 * math.sin(a.final_heading_rad)),
                    arrowprops={"arrowstyle": "->", "color": "black", "lw": 1.2}, zorder=9)


#: plan.png's resolution [dots per inch]
PLAN_DPI = 110
#: layers of zorder up to this are the map's (`draw_map`); the plan's (`draw_plan`) lie above
MAP_ZORDER = 3


@dataclass(eq=False)
class PlanCanvas:
    """plan.png with its map drawn (`map_canvas`), waiting for a plan's layers
    (`write_plan_figure`).

    The map is what the scenario and its mesh alone fix (mesh, keep-outs, footprints,
    target, axes), so it can be drawn before any aircraft is planned: the figure worker
    draws it while the plan is made. key: what the map was drawn from (`_map_key`)."""

    canvas: object
    panels: tuple
    key: tuple


def _map_key(scenario: Scenario, mesh: Mesh) -> tuple:
    """What plan.png's map is drawn from. The geometries themselves, not their ids: a tuple
    compares its items by identity first, so the same objects (the scenario's and its
    plan's) compare at once, and others by value."""
    sc = scenario
    return (sc.name, sc.domain, sc.target, sc.footprints, sc.keepouts,
            sc.limits.min_turn_radius_m, mesh.vertices.tobytes(), mesh.triangles.tobytes())


def map_canvas(scenario: Scenario, mesh: Mesh) -> PlanCanvas:
    """plan.png's figure with the map in both panels (the whole map, a zoom on the target's
    gates) drawn on its Agg canvas (a bare matplotlib Figure: no pyplot, no global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    sc = scenario
    fig = Figure(figsize=(15, 7.5), dpi=PLAN_DPI)
    ax, zoom = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.25, 1]})
    cx, cy = np.asarray(sc.target.centroid.coords[0])
    half = max(8.0 * sc.limits.min_turn_radius_m, 3 * math.sqrt(sc.target.area))
    near = (cx - half, cy - half, cx + half, cy + half)
    for axis, window in ((ax, None), (zoom, near)):
        draw_map(axis, sc, mesh, window=window)
        axis.set_aspect("equal")
        axis.set_xlabel("east [m]")
        axis.set_ylabel("north [m]")
    minx, miny, maxx, maxy = sc.domain.bounds
    ax.set_xlim(minx, maxx)
    ax.set_ylim(miny, maxy)
    zoom.set_xlim(near[0], near[2])
    zoom.set_ylim(near[1], near[3])
    zoom.set_title("approach to the target")
    fig.subplots_adjust(left=0.045, right=0.995, bottom=0.07, top=0.955, wspace=0.12)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return PlanCanvas(canvas, (ax, zoom), _map_key(sc, mesh))


def write_plan_figure(plan: Plan, path: Path, drawn: PlanCanvas | None = None) -> Path:
    """plan.png: `map_canvas` (drawn's, if drawn from the same map, else drawn now) with the
    plan's layers and the title drawn over it. They are drawn in the order the axes would
    draw them (by zorder, each above every map layer), so the pixels are those of the whole
    figure drawn at once."""
    if drawn is None or drawn.key != _map_key(plan.scenario, plan.mesh):
        drawn = map_canvas(plan.scenario, plan.mesh)
    ax = drawn.panels[0]
    for axis in drawn.panels:
        before = {id(a) for a in axis.get_children()}
        draw_plan(axis, plan)
        if axis is ax:
            sc = plan.scenario
            ax.set_title(f"{sc.name}: {plan.stage} plan, common arrival "
                         f"{plan.arrival_time_s:.2f} s")
            ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
            axis.draw_artist(ax.title)  # outside the axes: nothing else draws there
        layers = [a for a in axis.get_children() if id(a) not in before]
        if any(a.get_zorder() <= MAP_ZORDER for a in layers):
            raise ValueError("a plan layer at or below the map's zorder")
        for layer in sorted(layers, key=lambda a: a.get_zorder()):
            axis.draw_artist(layer)
    return save_pixels(np.asarray(drawn.canvas.buffer_rgba()), path, dpi=PLAN_DPI)
