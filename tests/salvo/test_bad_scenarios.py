"""The bad-scenario corpus: every file is a distinct user mistake with its exact message.

Each file in tests/data/bad_scenarios/ must make `salvo plan` print exactly
`salvo plan: error: <path>: <message>` on one line of stderr, nothing on a traceback, and exit
with code 2. The messages are listed in expected.tsv (file name, tab, message).
"""

import contextlib
import io
from pathlib import Path

import pytest

from harness.cli import main

CORPUS = Path(__file__).resolve().parents[1] / "data" / "bad_scenarios"
EXPECTED = dict(line.split("\t", 1) for line in
                (CORPUS / "expected.tsv").read_text(encoding="utf-8").splitlines())


def test_corpus_is_complete():
    files = sorted(p.name for p in CORPUS.glob("*.toml"))
    assert len(files) >= 30
    assert sorted(EXPECTED) == files
    assert len(set(EXPECTED.values())) == len(EXPECTED), "each file is a distinct mistake"


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bad_scenario_gives_its_message(name, tmp_path):
    path = CORPUS / name
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main(["plan", str(path), "-o", str(tmp_path), "--seed-only", "--no-figure"])
    assert code == 2
    assert err.getvalue() == f"salvo plan: error: {path}: {EXPECTED[name]}\n"
    assert not (tmp_path / "plan.json").exists()
