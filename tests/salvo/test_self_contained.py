"""The repository stands alone: a copy of the checkout with nothing beside it plans both shipped
scenarios with the same bytes, no tracked file reaches outside the repository, and the built
wheel carries the example scenarios so `salvo plan paper_strike` works after `pip install`."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ("paper_strike", "helsinki_block")
#: A path that climbs out of the repository (`../x` from the top, `../../x` from a sub-folder).
_OUTSIDE = re.compile(r"(?<![\w.])(\.\./)+(shared|\.library|\.mirror)\b|/work/")


def _tracked() -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                             check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [p for p in out.decode().split("\0") if p and (ROOT / p).is_file()]


def _plan(code_dir: Path, cwd: Path, scenario: str, out: Path) -> bytes:
    """`salvo plan --seed-only` with the code of `code_dir` first on the path; plan.json bytes."""
    env = {**os.environ, "PYTHONPATH": str(code_dir)}
    run = subprocess.run([sys.executable, "-m", "harness.cli", "plan", scenario, "--seed-only",
                          "-o", str(out)], cwd=cwd, env=env, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, f"{scenario}: exit {run.returncode}: {run.stderr.strip()}"
    return (out / "plan.json").read_bytes()


def test_no_tracked_file_reads_outside_the_repository():
    offenders = []
    for rel in _tracked():
        if not rel.endswith((".py", ".toml", ".cfg", ".json", ".sh", ".txt")) and rel != ".ci/run":
            continue
        for n, line in enumerate((ROOT / rel).read_text(errors="replace").splitlines(), 1):
            if _OUTSIDE.search(line) and rel != "tests/salvo/test_self_contained.py":
                offenders.append(f"{rel}:{n}: {line.strip()}")
    assert not offenders, "\n".join(offenders)


@pytest.fixture(scope="module")
def alone(tmp_path_factory) -> Path:
    """The tracked files of this checkout copied into a folder with nothing beside it."""
    copy = tmp_path_factory.mktemp("alone") / "salvo"
    for rel in _tracked():
        dst = copy / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, dst)
    assert [p.name for p in copy.parent.iterdir()] == ["salvo"]
    return copy


def test_copy_with_nothing_beside_it_plans_both_scenarios(alone, tmp_path):
    copy = alone
    for name in SCENARIOS:
        in_copy = _plan(copy, copy, f"scenarios/{name}.toml", tmp_path / f"copy-{name}")
        here = _plan(ROOT, ROOT, f"scenarios/{name}.toml", tmp_path / f"here-{name}")
        assert hashlib.sha256(in_copy).hexdigest() == hashlib.sha256(here).hexdigest(), name
    # the buildings came with the copy
    features = json.loads((copy / "scenarios/data/helsinki-center-buildings.geojson")
                          .read_text())["features"]
    assert len(features) == 486


def test_wheel_carries_the_examples_and_resolves_them_by_name(alone, tmp_path):
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                            "--no-build-isolation", "-w", str(wheels), str(alone)],
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = wheels.glob("salvo-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for member in ("scenarios/paper_strike.toml", "scenarios/helsinki_block.toml",
                   "scenarios/data/helsinki-center-buildings.geojson",
                   "scenarios/data/README.md"):
        assert member in names, member
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)  # a wheel is installed by unpacking it
    empty = tmp_path / "elsewhere"
    empty.mkdir()
    for name in SCENARIOS:
        plan = json.loads(_plan(site, empty, name, empty / name))
        assert plan["scenario"]["name"] == name
