"""`salvo plan` as a user runs it: a fresh process per run, wall time, medians.

Cases: paper_strike with its figures, `--seed-only` with and without figures, and with
`--cases N` that many seeded city cases (bench/city_cases.py: 3 aircraft over the Helsinki
footprints, random target and starts), each a fresh `salvo plan` with figures.

With `--baseline REV` the code of git revision REV (`git archive` into a temporary folder,
first on PYTHONPATH) runs the same cases back to back with the working tree, the order
alternating per repeat, so a shared machine slows both alike; each line then gives the
baseline's median, the median of the per-repeat ratios, and whether plan.json came out
byte-identical (else the largest difference of the common arrival time).

    python bench/plan_cli.py [--repeats 5] [--cases 10] [--baseline REV] [--city-repeats 1]

Each measured code is byte-compiled first (`byte_compile`: what an install leaves).

Solver caches: each code keeps its own, empty at the start, so the city summary gives the
first run of each case (its solvers built: a user's first plan of a new map) and the later
runs (`--city-repeats` ≥ 2: loaded, as when re-planning it) apart.
"""

from __future__ import annotations

import argparse
import compileall
import hashlib
import io
import json
import os
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from city_cases import write_cases  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: top-level folders a measured revision needs (those it has)
PACKAGES = ("salvo", "harness", "planner", "mavlink_bridge", "sim", "scenarios")
PAPER = ROOT / "scenarios" / "paper_strike.toml"
TARGETS = {"paper_strike": 1.0, "paper_strike --seed-only": 0.4}
#: code measured as "ours": None = the working tree (see --rev)
OURS: Path | None = None


def checkout(rev: str) -> Path:
    """The packages of git revision rev, extracted into a temporary folder."""
    tops = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "--name-only", rev], check=True,
                          capture_output=True, text=True).stdout.split()
    packages = [p for p in PACKAGES if p in tops]  # harness/ and scenarios/ came later
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, *packages], check=True,
                             capture_output=True).stdout
    where = Path(tempfile.mkdtemp(prefix="salvo-baseline-"))
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(where, filter="data")
    return where


def byte_compile(code: Path) -> None:
    """Write the bytecode of code's packages, as an install does (pip compiles what it
    installs; an editable install writes it on first import): a user's fresh process reads
    it. Without it, and with PYTHONDONTWRITEBYTECODE in the environment, every run compiles
    salvo's modules again (paper_strike: 1.69 s against 1.65 s wall, medians of 8
    alternating runs)."""
    for package in PACKAGES:
        if (code / package).is_dir():
            compileall.compile_dir(str(code / package), quiet=1)


def cli_module(code: Path) -> str:
    """The module of the `salvo` command in that code (salvo.cli before the layers)."""
    return "harness.cli" if (code / "harness" / "cli.py").exists() else "salvo.cli"


def run_plan(code: Path | None, scenario: Path, extra: list[str], out: Path,
             cache: Path) -> dict:
    """One fresh `salvo plan` (`python -m` its CLI module, of code, else the working tree)
    with the solver cache folder `cache`: wall time [s], exit code, sha256 and arrival time of
    plan.json."""
    env = dict(os.environ)
    env["SALVO_SOLVER_CACHE"] = str(cache)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(code if code is not None else ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", cli_module(code or ROOT), "plan", str(scenario),
                           "-o", str(out), *extra], capture_output=True, text=True, env=env,
                          cwd=code if code is not None else ROOT)
    wall = time.perf_counter() - t0
    doc = out / "plan.json"
    result = {"wall_s": wall, "code": proc.returncode, "sha": None, "arrival_s": None}
    if proc.returncode == 0 and doc.exists():
        raw = doc.read_bytes()
        result["sha"] = hashlib.sha256(raw).hexdigest()
        result["arrival_s"] = json.loads(raw)["arrival_time_s"]
    elif proc.returncode != 2:
        print(proc.stderr[-2000:], file=sys.stderr)
    return result


def compare(name: str, scenario: Path, extra: list[str], repeats: int, base: Path | None,
            scratch: Path) -> dict:
    """repeats fresh runs of the working tree (and the baseline, order alternating). Each code
    keeps its own solver cache under scratch/.. (empty at the start of the benchmark), so a
    solver one builds is never loaded by the other: the first run of a scenario pays its
    solver construction, as a user's first plan of a new map does, and later ones load it."""
    ours, theirs = [], []
    for k in range(repeats):
        runs = [(None, ours)] + ([(base, theirs)] if base is not None else [])
        for code, sink in runs if k % 2 == 0 else runs[::-1]:
            code = OURS if sink is ours else code
            cache = scratch.parent / ("solvers-ours" if sink is ours else "solvers-baseline")
            sink.append(run_plan(code, scenario, extra, scratch / str(len(ours) + len(theirs)),
                                 cache))
    line = {"name": name, "ours": ours, "theirs": theirs}
    med = statistics.median(r["wall_s"] for r in ours)
    walls = ", ".join(f"{r['wall_s']:.2f}" for r in ours)
    text = f"{name}: median {med:.2f} s (runs: {walls}; exit {ours[0]['code']})"
    if theirs:
        ratio = statistics.median(a["wall_s"] / b["wall_s"]
                                  for a, b in zip(ours, theirs, strict=True))
        same = {r["sha"] for r in ours} == {r["sha"] for r in theirs}
        a, b = ours[0]["arrival_s"], theirs[0]["arrival_s"]
        diff = ("byte-identical plan.json" if same else "plan.json differs" + (
            f": arrival by {abs(a - b) * 1e3:.2g} ms" if a is not None and b is not None
            else ""))
        text += (f"; baseline {statistics.median(r['wall_s'] for r in theirs):.2f} s "
                 f"(exit {theirs[0]['code']}), ratio {ratio:.2f}; {diff}")
    if name in TARGETS:
        text += f"; target <= {TARGETS[name]:g} s {'met' if med <= TARGETS[name] else 'MISSED'}"
    print(text, flush=True)
    return line


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cases", type=int, default=10, help="city cases (0: none)")
    ap.add_argument("--city-repeats", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0, help="city case generator seed")
    ap.add_argument("--baseline", metavar="REV")
    ap.add_argument("--rev", metavar="REV",
                    help="measure git revision REV instead of the working tree")
    ap.add_argument("--skip-paper", action="store_true")
    args = ap.parse_args()
    base = checkout(args.baseline) if args.baseline else None
    global OURS
    OURS = checkout(args.rev) if args.rev else None
    for code in (OURS or ROOT, base):
        if code is not None:
            byte_compile(code)
    try:
        run_all(args, base)
    finally:
        for where in (base, OURS):
            if where is not None:
                shutil.rmtree(where, ignore_errors=True)


def run_all(args, base: Path | None) -> None:
    with tempfile.TemporaryDirectory(prefix="salvo-plan-bench-") as tmp:
        scratch = Path(tmp)
        if not args.skip_paper:
            compare("helsinki_block", ROOT / "scenarios" / "helsinki_block.toml", [],
                    max(1, args.repeats // 2), base, scratch / "helsinki_block")
            for name, extra in (("paper_strike", []),
                                ("paper_strike --seed-only", ["--seed-only"]),
                                ("paper_strike --seed-only --no-figure",
                                 ["--seed-only", "--no-figure"]),
                                ("paper_strike --no-figure", ["--no-figure"])):
                compare(name, PAPER, extra, args.repeats, base, scratch / name.replace(" ", "_"))
        if args.cases:
            cases = write_cases(scratch / "cases", args.cases, seed=args.seed)
            lines = [compare(p.stem, p, [], args.city_repeats, base, scratch / p.stem)
                     for p in cases]
            for who in ("ours", "theirs"):
                if not any(ln[who] for ln in lines):
                    continue
                label = (f"rev {args.rev}" if args.rev else "working tree") if who == "ours" \
                    else f"baseline {args.baseline}"
                failed = sum(ln[who][0]["code"] != 0 for ln in lines)
                # the first run of a case builds its solvers; later ones load them
                for kind, pick in (("first run", lambda runs: runs[:1]),
                                   ("later runs", lambda runs: runs[1:])):
                    walls = [statistics.median(r["wall_s"] for r in pick(ln[who]))
                             for ln in lines if pick(ln[who])]
                    if walls:
                        print(f"city, {len(walls)} cases, {label}, {kind}: median "
                              f"{statistics.median(walls):.2f} s, max {max(walls):.2f} s, "
                              f"{failed} exit non-zero"
                              + ("; targets median <= 3 s, max <= 8 s" if who == "ours"
                                 else ""))


if __name__ == "__main__":
    main()
