"""`salvo check` / `salvo montecarlo` option errors: one line, exit code 2, before any flight."""

import contextlib
import io
import math

import pytest

from factories import PAPER
from harness.cli import main
from harness.closedloop import Conditions, conditions_dict
from salvo.cli_options import from_deg, towards_rad, wind, wind_or_speed


@pytest.mark.parametrize("args, message", [
    (["--wind", "fast"], "argument --wind: expected SPEED@DIR (SPEED in the scenario's units "
                         "or with m / ft, blowing from DIR degrees clockwise from north, e.g. "
                         "5@270), got 'fast'"),
    (["--wind", "1.2.3@90"], "argument --wind: expected SPEED@DIR (SPEED in the scenario's "
                             "units or with m / ft, blowing from DIR degrees clockwise from "
                             "north, e.g. 5@270), got '1.2.3@90'"),
    (["--start-skew", "A9=1"], "--start-skew: no aircraft 'A9' (have A1, A2, A3)"),
    (["--start-skew", "A1"], "--start-skew: expected ID=SECONDS, got 'A1'"),
    (["--tolerance", "0"], "argument --tolerance: must be > 0, got '0'"),
    (["--margin", "2"], "argument --margin: must be within [0, 1], got '2'"),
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
    assert code == 2 and err.getvalue() == "salvo montecarlo: error: argument --runs: must " \
                                           "be an integer >= 1, got '0'\n"


def test_wind_from_the_west_blows_east():
    w = wind("5@270")
    assert w.speed_m_s(0.3048) == pytest.approx(1.524)
    assert math.cos(w.towards_rad) == pytest.approx(1.0) and abs(math.sin(w.towards_rad)) < 1e-12
    to_north = wind("2@180").towards_rad  # from the south: blows north
    assert math.sin(to_north) == pytest.approx(1.0)
    assert wind("2m@180").speed_m_s(0.3048) == 2.0  # an explicit unit wins
    for deg in (0.0, 45.0, 90.0, 180.0, 269.5, 270.0, 359.0):
        assert from_deg(towards_rad(deg)) == pytest.approx(deg, abs=1e-9)
    assert wind_or_speed("5").from_deg is None


def test_report_writes_wind_speed_in_both_units_and_from_bearing():
    """`--wind 5@270` in a feet scenario: report.json says 5 ft/s = 1.524 m/s from 270°
    (it used to say wind_to_deg -360)."""
    c = Conditions(wind_m_s=wind("5@270").speed_m_s(0.3048), wind_to_rad=wind("5@270").towards_rad,
                   gust_sigma_m_s=0.3048, gps_noise_m=1.0)
    d = conditions_dict(c, "ft")
    assert d["units"] == "ft" and d["wind_speed"] == pytest.approx(5.0)
    assert d["wind_m_s"] == pytest.approx(1.524) and d["wind_from_deg"] == 270.0
    assert d["gust_sigma"] == pytest.approx(1.0) and d["gps_noise_m"] == 1.0
    assert "wind_to_deg" not in d
