"""Closed loop over the city corpus: `salvo check` on every scenario of bench/city_corpus.py.

Each corpus scenario (the same seeded draw, written as drawn; none edited) is checked as a user
would check it — a fresh `salvo check` process on the default ArduPlane model, in mission and
stream mode, calm and in a 1.5 m/s wind (from a seeded random direction per scenario) with GPS
σ 1 m. A scenario the planner refuses ("no path", exit 2) is counted as not planned; a run that
ends with any other non-zero exit and no report counts as a failed run. From each report: pass,
arrival spread, building entries, the stage of the plan flown (the seed plan where the optimal
stage failed under the check's own planning conditions), and per aircraft the closest the true
track came to a footprint and how much of the 3 m offset it used (`offset_margin_used_m`:
offset − that clearance), and its largest cross-track error: the distance of its true track
(the check's truth log) from its planned transit between its release and its planned arrival,
overall and where the true track is within 10 m of a keep-out — the figure a tracking margin
has to cover.

    python bench/city_closedloop.py --cases 30 --seed 13 -o out/corpus_loop   # table on stdout

Runs one check at a time (the ground-timed flow keeps time on the wall clock, so a loaded
machine degrades it); results are kept in OUT/results.jsonl and a rerun skips what is there
(`--rescore` recomputes the cross-track figures from the kept folders).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from city_cases import GEOJSON, ROOT, to_toml  # noqa: E402
from city_corpus import corpus  # noqa: E402

#: (label, extra `salvo check` arguments) of the conditions; the wind's direction is per case
CONDITIONS = (("calm", []), ("wind", ["--gps-noise", "1m"]))
WIND_M_S = 1.5
#: cross-track "near buildings": true-track points within this of a keep-out [m]
NEAR_M = 10.0
MODES = ("mission", "stream")


def check(path: Path, mode: str, label: str, extra: list[str], out: Path, seed: int) -> dict:
    """One fresh `salvo check`; its report's figures (or the exit code and last stderr line)."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "harness.cli", "check", str(path), "--mode",
                           mode, "-o", str(out), "--seed", str(seed), *extra],
                          capture_output=True, text=True, cwd=ROOT)
    row = {"mode": mode, "conditions": label, "exit": proc.returncode,
           "wall_s": round(time.perf_counter() - t0, 1)}
    report = out / "report.json"
    if not report.exists():
        lines = proc.stderr.strip().splitlines() or proc.stdout.strip().splitlines() or [""]
        row["message"] = lines[-1][:300]
        return row
    doc = json.loads(report.read_text())
    row.update(passed=doc["passed"], reason=doc["reason"], spread_s=doc["arrival_spread_s"],
               entries=doc["building_entries"],
               clearance_m={a["id"]: a["min_footprint_clearance_m"] for a in doc["aircraft"]},
               used_m={a["id"]: a["offset_margin_used_m"] for a in doc["aircraft"]})
    row["xtrack_m"], row["xtrack_near_m"] = _cross_track(out, doc)
    row["stage"] = json.loads((out / "plan.json").read_text())["stage"]
    return row


def _cross_track(out: Path, report: dict) -> tuple[dict, dict]:
    """Per aircraft, the largest distance [m] of its true track (OUT/logs/ID.truth.csv) from
    its planned transit (plan.json, phase > 0) between its release and its planned arrival;
    and the largest over the points within NEAR_M of a keep-out (where a tracking margin
    matters)."""
    import shapely

    plan = json.loads((out / "plan.json").read_text())
    keepouts = shapely.union_all([shapely.Polygon(r) for r in plan["scenario"]["keepouts_m"]])
    epoch = report["ground_timed"]["release_epoch_sim_s"]
    held = report["ground_timed"]["aircraft"]
    worst, near = {}, {}
    for a in plan["aircraft"]:
        tr = a["trajectory"]
        keep = np.asarray(tr["phase"]) > 0
        line = shapely.linestrings(np.column_stack([tr["x_m"], tr["y_m"]])[keep])
        truth = np.genfromtxt(out / "logs" / f"{a['id']}.truth.csv", delimiter=",",
                              names=True, dtype=None, encoding="utf-8")
        t = truth["t_s"] - epoch
        span = (t >= held[a["id"]]["release_s"]) & (t <= plan["arrival_time_s"])
        pts = shapely.points(truth["x_m"][span], truth["y_m"][span])
        off = shapely.distance(line, pts)
        close = shapely.distance(keepouts, pts) <= NEAR_M
        worst[a["id"]] = float(off.max()) if span.any() else None
        near[a["id"]] = float(off[close].max()) if close.any() else None
    return worst, near


def rescore(rows: list[dict], out: Path) -> list[dict]:
    """The cross-track figures of every row recomputed from its kept folder."""
    for r in rows:
        where = out / r["name"] / f"{r['mode']}_{r['conditions']}"
        if "passed" in r and (where / "report.json").exists():
            r["xtrack_m"], r["xtrack_near_m"] = _cross_track(
                where, json.loads((where / "report.json").read_text()))
    return rows


def _not_planned(row: dict) -> bool:
    """The planner refused the scenario (exit 2, no report)."""
    return row["exit"] == 2 and "passed" not in row


def summary(rows: list[dict]) -> str:
    """Per scenario and run: pass / spread / entries; then the totals against issue #13."""
    names = sorted({r["name"] for r in rows})
    runs = [f"{m} {c}" for m in MODES for c, _ in CONDITIONS]
    lines = [f"{'scenario':<11} " + " | ".join(f"{r:<22}" for r in runs)]
    planned, passed_all, entries, used, xtrack, xnear = 0, 0, 0, [], [], []
    seed_flown = set()
    for name in names:
        mine = {f"{r['mode']} {r['conditions']}": r for r in rows if r["name"] == name}
        refused = [r for r in mine.values() if _not_planned(r)]
        if refused:
            lines.append(f"{name:<11} not planned: {refused[0]['message']}")
            continue
        planned += 1
        cells, ok = [], True
        for run in runs:
            r = mine.get(run)
            if r is None or "passed" not in r:
                cells.append(f"{'no report' if r else '-':<22}")
                ok = False
                continue
            ok &= r["passed"]
            if r.get("stage") == "seed":
                seed_flown.add(name)
            entries += r["entries"]
            used += [v for v in r["used_m"].values() if v is not None]
            xtrack += [v for v in r["xtrack_m"].values() if v is not None]
            xnear += [v for v in r.get("xtrack_near_m", {}).values() if v is not None]
            cells.append(f"{'pass' if r['passed'] else 'FAIL'} {r['spread_s'] or 0:.3f} s "
                         f"{r['entries']} in".ljust(22))
        passed_all += ok
        lines.append(f"{name:<11} " + " | ".join(cells))
    used_a = np.asarray(used) if used else np.zeros(1)
    xt = np.asarray(xtrack) if xtrack else np.zeros(1)
    xn = np.asarray(xnear) if xnear else np.zeros(1)
    lines += ["", f"planned scenarios passing all four runs: {passed_all} of {planned} "
              f"(target >= 95 %); building entries: {entries} (target 0)",
              f"planned scenarios whose optimal stage failed under the check's conditions "
              f"(seed plan flown): {len(seed_flown)} of {planned}"
              + (f" ({', '.join(sorted(seed_flown))})" if seed_flown else "") + " (target 0)",
              f"offset used by the flown tracks (offset - closest approach to a footprint), "
              f"per aircraft and run: median {np.median(used_a):.2f} m, p95 "
              f"{np.percentile(used_a, 95):.2f} m, max {used_a.max():.2f} m",
              f"largest cross-track error from the release to the arrival, per aircraft and "
              f"run: median {np.median(xt):.2f} m, p95 {np.percentile(xt, 95):.2f} m, "
              f"max {xt.max():.2f} m",
              f"the same within {NEAR_M:g} m of a keep-out: median {np.median(xn):.2f} m, p95 "
              f"{np.percentile(xn, 95):.2f} m, p99 {np.percentile(xn, 99):.2f} m, "
              f"max {xn.max():.2f} m"]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=30)
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "out" / "corpus_loop")
    ap.add_argument("--only", nargs="*", default=None, metavar="NAME",
                    help="scenarios to (re)run, e.g. corpus_07 (their earlier rows replaced)")
    ap.add_argument("--rescore", action="store_true",
                    help="recompute the cross-track figures of the kept runs, then the table")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    results = args.out / "results.jsonl"
    rows = [json.loads(ln) for ln in results.read_text().splitlines()] if results.exists() \
        else []
    if args.rescore:
        rows = rescore(rows, args.out)
        results.write_text("".join(json.dumps(r) + "\n" for r in rows))
        print(summary(rows))
        return
    if args.only:
        rows = [r for r in rows if r["name"] not in args.only]
        results.write_text("".join(json.dumps(r) + "\n" for r in rows))
    done = {(r["name"], r["mode"], r["conditions"]) for r in rows}
    rng = np.random.default_rng(args.seed)
    rel = os.path.relpath(GEOJSON, args.out.resolve())
    for k, table in enumerate(corpus(args.cases, seed=args.seed, geojson=rel)):
        path = args.out / f"{table['name']}.toml"
        path.write_text(to_toml(table))
        wind = ["--wind", f"{WIND_M_S}m@{int(rng.integers(0, 360))}"]
        if args.only and table["name"] not in args.only:
            continue
        for mode, label, extra in [(m, c, e) for m in MODES for c, e in CONDITIONS]:
            if (table["name"], mode, label) in done:
                continue
            row = {"name": table["name"], **check(
                path, mode, label, [*extra, *(wind if label == "wind" else [])],
                args.out / table["name"] / f"{mode}_{label}", seed=k)}
            rows.append(row)
            print(json.dumps(row), flush=True, file=sys.stderr)
            with results.open("a") as fh:
                fh.write(json.dumps(row) + "\n")
            if _not_planned(row):
                break  # the other runs would say the same
    print(summary(rows))


if __name__ == "__main__":
    main()
