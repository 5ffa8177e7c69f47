"""`salvo check` / `salvo montecarlo` option errors: one line, exit code 2, before any flight."""

import contextlib
import io
import math

import pytest

from factories import PAPER
from harness.check_cli import parse_wind
from harness.cli import main


@pytest.mark.parametrize("args, message", [
    (["--wind", "fast"], "--wind: expected SPEED@DIR (e.g. 5@270), got 'fast'"),
    (["--start-skew", "A9=1"], "--start-skew: no aircraft 'A9' (have A1, A2, A3)"),
    (["--start-skew", "A1"], "--start-skew: expected ID=SECONDS, got 'A1'"),
    (["--tolerance", "0"], "--tolerance: must be positive, got 0"),
    (["--margin", "2"], "--margin: expected a fraction in [0, 1], got 2"),
])
def test_check_option_errors(tmp_path, args, message):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["check", str(PAPER), "-o", str(tmp_path), *args])
    assert code == 2
    assert err.getvalue() == f"salvo check: error: {message}\n"


def test_montecarlo_option_errors(tmp_path):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["montecarlo", str(PAPER), "--runs", "0", "-o", str(tmp_path)])
    assert code == 2 and err.getvalue() == "salvo montecarlo: error: --runs: must be at least " \
                                           "1, got 0\n"


def test_wind_from_the_west_blows_east():
    speed, to = parse_wind("5@270", 0.3048)
    assert speed == pytest.approx(1.524)
    assert math.cos(to) == pytest.approx(1.0) and abs(math.sin(to)) < 1e-12
    _, to_north = parse_wind("2@180", 1.0)  # from the south: blows north
    assert math.sin(to_north) == pytest.approx(1.0)
