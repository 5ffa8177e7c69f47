"""Seeded corpus of random city scenarios over the Helsinki footprints, planned and refereed.

Each scenario (no draw is ever rejected for what the planner makes of it, and no file is
edited by hand): helsinki_block's map (486 OpenStreetMap footprints, ODbL, © OpenStreetMap
contributors; 3 m offset; v 3–9 m/s, 45 °/s, so R = 11.46 m); a target triangle or square of
10–18 m side, randomly turned, at a random open spot (the target grown by R + 2 m clear of
the offset keep-outs, so every edge has room for its straight final approach); 2 to (edges)
aircraft on distinct random edges, each starting 120–320 m from the target with a random
heading at a point where an orbit circle of radius R fits (the scenario's own orbit test).

Every scenario is planned with the full pipeline (planner.plan.plan: heuristic, then the
optimal stage with its recovery; `--fallback seed` keeps the seeds of a failure) and every
aircraft is flown by an independent referee written here — a hybrid A* of its own (32
headings, 2.25 m moves, its own raster and grid heuristic, unweighted, no analytic expansion,
no shortcuts; it never calls planner/search.py) that stops within 1 m and 6° of the pose one
turn radius before the arrival point. Its length (path + the last gap + R) is the best it finds
on its lattice, so it is near the shortest flyable length, a little above it. It says "no
path" when the approach pose, flown backwards, is boxed in (its flood runs out), or when its
search runs out; at its expansion budget (4x for aircraft the planner calls stuck) it is
undecided.

    python bench/city_corpus.py --cases 30 --seed 13 -o out/corpus   # table on stdout

The table: per scenario planned / no path (does the referee agree?) / optimal-stage failure;
per aircraft seed length / referee length; and a summary against the targets of issue #13.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

sys.path.insert(0, str(Path(__file__).resolve().parent))
from city_cases import BASE, GEOJSON, ROOT, _footprint_union, to_toml  # noqa: E402

R_M = BASE["limits"]["v_max"] / math.radians(BASE["limits"]["heading_rate_max_deg_s"])
HALF_M = 350.0


def corpus(count: int, *, seed: int, geojson: str = str(GEOJSON)) -> list[dict]:
    """`count` scenario tables (module docstring), reproducible by seed; geojson: the
    footprint file as the tables name it."""
    union = _footprint_union()
    shapely.prepare(union)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        sides = int(rng.choice([3, 4]))
        size = rng.uniform(10.0, 18.0)
        turn = rng.uniform(0.0, 2 * math.pi / sides)
        centre = rng.uniform(-250.0, 250.0, size=2)
        circum = size / (2 * math.sin(math.pi / sides))
        ang = turn + 2 * math.pi * np.arange(sides) / sides
        pts = np.column_stack([centre[0] + circum * np.cos(ang), centre[1] + circum * np.sin(ang)])
        target = Polygon(pts)
        if union.intersects(target.buffer(R_M + 2.0)):
            continue
        n = int(rng.integers(2, sides + 1))
        edges = rng.permutation(sides)[:n].tolist()
        starts = []
        while len(starts) < n:
            rho, bearing = rng.uniform(120.0, 320.0), rng.uniform(0.0, 2 * math.pi)
            p = centre + rho * np.array([math.cos(bearing), math.sin(bearing)])
            heading = rng.uniform(0.0, 2 * math.pi)
            if np.abs(p).max() > HALF_M - 1.0 or union.intersects(Point(p)):
                continue
            if not _orbit_fits(p, heading, union):
                continue
            starts.append((p, heading))
        out.append({
            "name": f"corpus_{len(out):02d}", **BASE,
            "target": {"polygon": [[round(x, 2), round(y, 2)] for x, y in pts.tolist()]},
            "keepouts": {"geojson": geojson},
            "aircraft": [{"id": f"A{k + 1}", "start": [round(float(p[0]), 1),
                                                       round(float(p[1]), 1)],
                          "heading_deg": round(math.degrees(h), 1), "speed": 9.0,
                          "altitude": 40.0 + 10 * k, "target_edge": int(e),
                          "final_heading_deg": "inward"}
                         for k, ((p, h), e) in enumerate(zip(starts, edges, strict=True))],
        })
    return out


def _orbit_fits(p, heading, union) -> bool:
    for side in (1, -1):
        c = (p[0] - side * R_M * math.sin(heading), p[1] + side * R_M * math.cos(heading))
        disk = Point(c).buffer(R_M, quad_segs=16)
        if np.abs(np.asarray(disk.bounds)).max() < HALF_M and not union.intersects(disk):
            return True
    return False


class Referee:
    """Unweighted hybrid A* on its own lattice and raster (module docstring)."""

    HEADINGS = 32
    CELL = 0.5          # raster [m]
    STATE = 0.75        # visited-table cell [m]
    COARSE = 4          # heuristic grid, in raster cells
    CLEAR = 0.2         # clearance [m]
    BUDGET = 400_000

    def __init__(self, scenario):
        self.sc = scenario
        free = scenario.free_space
        x0, y0, x1, y1 = scenario.domain.bounds
        self.x0, self.y0 = x0, y0
        self.w = math.ceil((x1 - x0) / self.CELL)
        self.h = math.ceil((y1 - y0) / self.CELL)
        xs = x0 + (np.arange(self.w) + 0.5) * self.CELL
        ys = y0 + (np.arange(self.h) + 0.5) * self.CELL
        eroded = free.buffer(-(self.CLEAR + self.CELL / math.sqrt(2)))
        shapely.prepare(eroded)
        xx, yy = np.meshgrid(xs, ys)
        mask = shapely.contains_xy(eroded, xx.ravel(), yy.ravel()).reshape(self.h, self.w)
        self.mask = mask
        self.flat = mask.ravel().tolist()
        hc, wc = math.ceil(self.h / self.COARSE), math.ceil(self.w / self.COARSE)
        pad = np.zeros((hc * self.COARSE, wc * self.COARSE), dtype=bool)
        pad[:self.h, :self.w] = mask
        self.coarse = pad.reshape(hc, self.COARSE, wc, self.COARSE).any(axis=(1, 3))

    def _free(self, x, y) -> bool:
        ix, iy = int((x - self.x0) / self.CELL), int((y - self.y0) / self.CELL)
        return 0 <= ix < self.w and 0 <= iy < self.h and self.flat[iy * self.w + ix]

    def _grid_distance(self, goal) -> list:
        """Dijkstra (pure Python, 8-connected) on the coarse grid from the goal; a lower
        bound after dividing by the octile excess and taking off two coarse diagonals."""
        hc, wc = self.coarse.shape
        c = self.COARSE * self.CELL
        open_ = self.coarse.ravel().tolist()
        dist = [math.inf] * (hc * wc)
        gi = int((goal[1] - self.y0) / c) * wc + int((goal[0] - self.x0) / c)
        dist[gi] = 0.0
        heap = [(0.0, gi)]
        steps = [(dy, dx, c * math.hypot(dx, dy)) for dy in (-1, 0, 1) for dx in (-1, 0, 1)
                 if dx or dy]
        while heap:
            d, i = heapq.heappop(heap)
            if d > dist[i]:
                continue
            iy, ix = divmod(i, wc)
            for dy, dx, cost in steps:
                jy, jx = iy + dy, ix + dx
                if 0 <= jy < hc and 0 <= jx < wc:
                    j = jy * wc + jx
                    if open_[j] and d + cost < dist[j]:
                        dist[j] = d + cost
                        heapq.heappush(heap, (d + cost, j))
        excess = math.sqrt(4 - 2 * math.sqrt(2))
        slack = 2 * math.sqrt(2) * c
        return [max(v / excess - slack, 0.0) for v in dist], wc, c

    def length(self, a, *, budget: int | None = None) -> float | None:
        """Best flyable length [m] the referee finds for aircraft a; None when there is
        none (the approach is boxed in, or everything reachable was searched); -1 when it gave
        up at its budget."""
        hf = a.final_heading_rad
        gx = a.arrival_point_m[0] - R_M * math.cos(hf)
        gy = a.arrival_point_m[1] - R_M * math.sin(hf)
        approach = LineString([(gx, gy), a.arrival_point_m])
        if approach.intersects(self.sc.keepout_union) or \
                approach.intersection(self.sc.target).length > 1e-6:
            return None
        budget = budget or self.BUDGET
        if self._search((gx, gy, hf + math.pi), None, budget // 4) is None:
            return None  # flown backwards from the approach pose, everything runs out
        return self._search((*a.start_m, a.start_heading_rad), (gx, gy, hf), budget)

    def _search(self, start, goal, budget) -> float | None:
        """A* from pose start to within 1 m and 6° of pose goal: g + gap + R [m]; goal None:
        a flood (no heuristic) — None when it runs out, -1 at the budget. None also when a
        search with a goal runs out."""
        n = self.HEADINGS
        dh = 2 * math.pi / n
        step = R_M * dh
        samples = 6
        x0, y0, h0 = start
        moves = []  # per heading bin: for each turn, sample offsets (end last)
        for b in range(n):
            h = h0 + b * dh
            per = []
            for turn in (1, 0, -1):
                offs = []
                for j in range(1, samples + 1):
                    s = step * j / samples
                    if turn == 0:
                        offs.append((s * math.cos(h), s * math.sin(h)))
                    else:
                        k = turn / R_M
                        offs.append(((math.sin(h + k * s) - math.sin(h)) / k,
                                     -(math.cos(h + k * s) - math.cos(h)) / k))
                per.append((turn, offs))
            moves.append(per)
        if goal is not None:
            gx, gy, hf = goal
            hgrid, wc, c = self._grid_distance((gx, gy))

        def heur(x, y, h):
            if goal is None:
                return 0.0
            hg = hgrid[int((y - self.y0) / c) * wc + int((x - self.x0) / c)]
            d = math.hypot(gx - x, gy - y)
            if d > 4 * R_M + 2.0:  # beyond 4R the shortest curvature-bounded path is CSC
                hg = max(hg, _csc_length((x, y, h), (gx, gy, hf)) - 2.0)
            return max(d - 1.0, hg)

        heap = [(heur(x0, y0, h0), 0.0, 0, x0, y0, 0)]
        best = {}
        count = 0
        tol = math.radians(6.0)
        while heap and count < budget:
            f, g, _, x, y, k = heapq.heappop(heap)
            key = (round(x / self.STATE), round(y / self.STATE), k % n)
            if best.get(key, math.inf) < g - 1e-9:
                continue
            count += 1
            if goal is not None:
                gap = math.hypot(gx - x, gy - y)
                if gap <= 1.0 and abs(math.remainder(h0 + k * dh - hf, 2 * math.pi)) <= tol:
                    return g + gap + R_M
            for turn, offs in moves[k % n]:
                if not all(self._free(x + ox, y + oy) for ox, oy in offs):
                    continue
                cx, cy = x + offs[-1][0], y + offs[-1][1]
                ck = k + turn
                ng = g + step
                ckey = (round(cx / self.STATE), round(cy / self.STATE), ck % n)
                if ng < best.get(ckey, math.inf) - 1e-9:
                    best[ckey] = ng
                    hc = heur(cx, cy, h0 + ck * dh)
                    if hc < math.inf:
                        heapq.heappush(heap, (ng + hc, ng, len(best), cx, cy, ck))
        return None if not heap else -1.0  # -1: gave up (budget)


def _csc_length(p, q) -> float:
    """Shortest of the four circle–straight–circle paths of radius R_M from pose p to pose q
    (tangent construction; each kept only if flying it ends on q)."""
    best = math.inf
    for s1 in (1, -1):
        c1 = (p[0] - s1 * R_M * math.sin(p[2]), p[1] + s1 * R_M * math.cos(p[2]))
        for s2 in (1, -1):
            c2 = (q[0] - s2 * R_M * math.sin(q[2]), q[1] + s2 * R_M * math.cos(q[2]))
            dx, dy = c2[0] - c1[0], c2[1] - c1[1]
            dist = math.hypot(dx, dy)
            if s1 == s2:
                options = [(math.atan2(dy, dx), dist)]
            elif dist >= 2 * R_M:
                off = math.asin(2 * R_M / dist)
                line = math.sqrt(dist * dist - 4 * R_M * R_M)
                options = [(math.atan2(dy, dx) + off, line), (math.atan2(dy, dx) - off, line)]
            else:
                continue
            for phi, line in options:
                a1 = (s1 * (phi - p[2])) % (2 * math.pi)
                a2 = (s2 * (q[2] - phi)) % (2 * math.pi)
                # fly it: arc on c1, the line, arc on c2
                h1 = p[2] + s1 * a1
                x = c1[0] + s1 * R_M * math.sin(h1)
                y = c1[1] - s1 * R_M * math.cos(h1)
                x, y = x + line * math.cos(h1), y + line * math.sin(h1)
                h2 = h1 + s2 * a2
                x = x - s2 * R_M * math.sin(h1) + s2 * R_M * math.sin(h2)
                y = y + s2 * R_M * math.cos(h1) - s2 * R_M * math.cos(h2)
                if math.hypot(x - q[0], y - q[1]) < 1e-6:
                    best = min(best, R_M * (a1 + a2) + line)
    return best


def run_case(path: Path) -> dict:
    """Plan one corpus file (heuristic, then optimal) and referee its aircraft."""
    from planner.plan import plan
    from salvo.errors import ScenarioError
    from salvo.scenario import load_scenario

    sc = load_scenario(path)
    row = {"name": sc.name, "aircraft": {}}
    t0 = time.perf_counter()
    try:
        result = plan(sc, fallback="seed")  # the seed plan comes back if optimal fails
    except ScenarioError as exc:
        row["status"] = "no path"
        row["message"] = str(exc)
        named = [part.split(":")[0].strip() for part in str(exc).split(": ", 2)[2].split("; ")]
        result = None
    else:
        named = []
        row["status"] = "planned" if result.stage == "optimal" else "optimal failed"
        if result.stage != "optimal":
            row["message"] = result.status
    row["plan_s"] = round(time.perf_counter() - t0, 2)
    referee = Referee(sc)
    for a in sc.aircraft:
        t1 = time.perf_counter()
        # a 'no path' is checked with four times the budget
        ref = referee.length(a, budget=4 * Referee.BUDGET if a.id in named else None)
        entry = {"referee_m": ref, "referee_s": round(time.perf_counter() - t1, 2),
                 "no_path": a.id in named}
        if result is not None:
            seed = next(ap.seed for ap in result.aircraft if ap.aircraft.id == a.id)
            entry.update(seed_m=seed.length_m, source=seed.source)
        row["aircraft"][a.id] = entry
    return row


def summary(rows: list[dict]) -> str:
    lines = [f"{'scenario':<11} {'result':<15} {'aircraft: seed/referee (source)'}"]
    false_no, opt_fail, ratios, unknown = 0, 0, [], 0
    for row in rows:
        cells = []
        for ident, e in row["aircraft"].items():
            ref = e["referee_m"]
            if e.get("seed_m") is not None and ref and ref > 0:
                ratios.append(e["seed_m"] / ref)
                cells.append(f"{ident} {e['seed_m'] / ref:.2f} ({e['source'][0]})")
            elif e["no_path"]:
                verdict = "referee: none" if ref is None else (
                    "referee gave up" if ref < 0 else f"referee {ref:.0f} m")
                cells.append(f"{ident} no path, {verdict}")
            else:
                cells.append(f"{ident} -")
        result = row["status"]
        if row["status"] == "no path":
            wrong = [e for e in row["aircraft"].values()
                     if e["no_path"] and e["referee_m"] is not None and e["referee_m"] > 0]
            gave_up = [e for e in row["aircraft"].values()
                       if e["no_path"] and e["referee_m"] is not None and e["referee_m"] < 0]
            false_no += bool(wrong)
            unknown += bool(gave_up and not wrong)
            result += " (agrees)" if not wrong and not gave_up else \
                " (REFEREE FLIES)" if wrong else " (unknown)"
        if row["status"] == "optimal failed":
            opt_fail += 1
        lines.append(f"{row['name']:<11} {result:<15} {'; '.join(cells)}")
    n = len(rows)
    within = sum(r <= 1.15 for r in ratios)
    share = within / len(ratios) if ratios else float("nan")
    lines += [
        "",
        f"false 'no path': {false_no} of {n} scenarios (target <= 1)"
        + (f"; {unknown} undecided (referee budget)" if unknown else ""),
        f"optimal-stage failures with a seed: {opt_fail} of "
        f"{sum(r['status'] != 'no path' for r in rows)} planned (target 0)",
        f"seed <= 1.15 x referee: {within} of {len(ratios)} aircraft = {100 * share:.1f} % "
        f"(target >= 95 %); worst {max(ratios, default=float('nan')):.2f}, "
        f"median {float(np.median(ratios)) if ratios else float('nan'):.3f}",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=30)
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "out" / "corpus")
    ap.add_argument("--only", type=int, nargs="*", help="case numbers to (re)run")
    ap.add_argument("--referee-budget", type=int, default=Referee.BUDGET,
                    help="referee expansions per aircraft (4x for a planner's 'no path')")
    args = ap.parse_args()
    Referee.BUDGET = args.referee_budget
    args.out.mkdir(parents=True, exist_ok=True)
    results = args.out / "results.jsonl"
    done = {}
    if results.exists():
        for line in results.read_text().splitlines():
            row = json.loads(line)
            done[row["name"]] = row
    rel = os.path.relpath(GEOJSON, args.out.resolve())
    for k, table in enumerate(corpus(args.cases, seed=args.seed, geojson=rel)):
        path = args.out / f"{table['name']}.toml"
        path.write_text(to_toml(table))
        if table["name"] in done and not (args.only and k in args.only):
            continue
        if args.only and k not in args.only:
            continue
        row = run_case(path)
        done[row["name"]] = row
        print(json.dumps(row), flush=True, file=sys.stderr)
        results.write_text("".join(json.dumps(r) + "\n" for r in done.values()))
    rows = [done[f"corpus_{k:02d}"] for k in range(args.cases) if f"corpus_{k:02d}" in done]
    print(summary(rows))


if __name__ == "__main__":
    main()
