"""The bad-input corpus of the command line: every command, each option given a malformed
value, exits 2 with exactly one line on stderr (`salvo CMD: error: ...` naming the option and
the value) and no traceback — before any flight, upload or socket."""

from __future__ import annotations

import contextlib
import io

import pytest

from factories import PAPER
from harness.cli import main

SCN = str(PAPER)
#: command → (fixed arguments, [(malformed options, text the error must contain)])
CORPUS = {
    "plan": ([SCN], [
        (["--time-limit", "abc"], "argument --time-limit: expected a finite number, got 'abc'"),
        (["--time-limit", "-1"], "argument --time-limit: must be > 0, got '-1'"),
        (["--margin", "2"], "argument --margin: must be within [0, 1], got '2'"),
        (["--margin", "nan"], "argument --margin: expected a finite number, got 'nan'"),
        (["--fallback", "maybe"], "argument --fallback: invalid choice: 'maybe'"),
        (["--bogus"], "unrecognized arguments: --bogus"),
    ]),
    "export": (["{plan}", "-o", "{tmp}"], [
        (["--format", "shp"], "--format 'shp': unknown (expected one of waypoints, plan"),
        (["--format", "stream", "--rate", "0"], "argument --rate: must be > 0, got '0'"),
        (["--format", "stream", "--rate", "fast"], "argument --rate: expected a finite number"),
        (["--format", "plan", "--release", "tomorrow"],
         "--release 'tomorrow': not an ISO date-time"),
        (["--format", "plan", "--release", "+soon"], "--release '+soon': expected +SECONDS"),
        (["--format", "plan", "--release", "2025-05-01T12:00:00"],
         "give a timezone, e.g. 2025-05-01T12:00:00Z"),
        (["--format", "plan", "--dialect", "inav"], "argument --dialect: invalid choice"),
    ]),
    "upload": (["{plan}"], [
        (["--connect", "A1"], "--connect 'A1': expected AIRCRAFT=URL or AIRCRAFT=URL#SYSID"),
        (["--connect", "A1=udpin:0.0.0.0:1#x"], "--connect 'A1=udpin:0.0.0.0:1#x': expected"),
        (["--connect", "A1=udpin:0.0.0.0:1", "--heartbeat-timeout", "-1"],
         "argument --heartbeat-timeout: must be > 0, got '-1'"),
        (["--connect", "A1=udpin:0.0.0.0:1", "--backend", "dronekit"],
         "argument --backend: invalid choice"),
        ([], "the following arguments are required: --connect"),
    ]),
    "fly": (["{plan}", "--connect", "A1=udpin:127.0.0.1:1"], [
        (["--timeout", "-5"], "argument --timeout: must be >= 0, got '-5'"),
        (["--timeout", "inf"], "argument --timeout: expected a finite number, got 'inf'"),
        (["--release", "+x"], "--release '+x': expected +SECONDS"),
        (["--stream"], "--stream: needs --ground-timed"),
    ]),
    "sim": ([SCN, "--duration", "1"], [
        (["--wind", "1,0"], "argument --wind: expected SPEED@DIR"),
        (["--wind", "1.2.3@90"], "argument --wind: expected SPEED@DIR"),
        (["--wind", "5@361"], "argument --wind: DIR must be within [0, 360] degrees, got '5@361'"),
        (["--wind=-5@90"], "argument --wind: SPEED must be >= 0, got '-5'; in '-5@90'"),
        (["--wind", "-5@90"], "argument --wind: expected one argument"),
        (["--gusts", "-1"], "argument --gusts: must be >= 0, got '-1'"),
        (["--gust-tau", "0"], "argument --gust-tau: must be > 0, got '0'"),
        (["--gps-noise", "1km"], "argument --gps-noise: expected a number in the scenario's "
                                 "units or with m / ft"),
        (["--heading-noise", "x"], "argument --heading-noise: expected a finite number"),
        (["--speedup", "-1"], "argument --speedup: must be >= 0, got '-1'"),
        (["--base-port", "70000"], "argument --base-port: must be a UDP port 1..65535"),
        (["--vehicles", "0"], "argument --vehicles: must be an integer >= 1, got '0'"),
        (["--vehicles", "2.5"], "argument --vehicles: expected an integer, got '2.5'"),
        (["--physics-hz", "0"], "argument --physics-hz: must be > 0, got '0'"),
        (["--physics-hz", "40"], "physics_hz 40.0 outside [50, 2000]"),
        (["--seed", "-1"], "argument --seed: must be an integer >= 0, got '-1'"),
        (["--processes", "9"], "processes 9 outside [1, 3]"),
        (["--duration", "0"], "argument --duration: must be > 0, got '0'"),
        (["--gps-latency", "-0.1"], "argument --gps-latency: must be >= 0"),
    ]),
    "check": ([SCN, "-o", "{tmp}"], [
        (["--wind", "1.2.3@90"], "argument --wind: expected SPEED@DIR"),
        (["--wind", "5"], "argument --wind: expected SPEED@DIR"),
        (["--wind", "5@west"], "argument --wind: expected SPEED@DIR"),
        (["--gusts", "x"], "argument --gusts: expected a number in the scenario's units"),
        (["--gps-noise=-1m"], "argument --gps-noise: must be >= 0, got '-1m'"),
        (["--seed", "x"], "argument --seed: expected an integer, got 'x'"),
        (["--mode", "fast"], "argument --mode: invalid choice: 'fast'"),
        (["--tolerance", "nan"], "argument --tolerance: expected a finite number, got 'nan'"),
        (["--speedup", "0"], "argument --speedup: must be > 0, got '0'"),
        (["--margin", "-0.1"], "argument --margin: must be within [0, 1], got '-0.1'"),
        (["--link-loss", "1"], "argument --link-loss: must be within [0, 1), got '1'"),
        (["--start-skew", "A1=x"], "--start-skew: expected ID=SECONDS, got 'A1=x'"),
        (["--start-skew", "A7=1"], "--start-skew: no aircraft 'A7'"),
        (["--signing-key", "{tmp}/missing.key"], "missing.key"),
    ]),
    "montecarlo": ([SCN, "-o", "{tmp}", "--runs", "2"], [
        (["--runs", "0"], "argument --runs: must be an integer >= 1, got '0'"),
        (["--runs", "many"], "argument --runs: expected an integer, got 'many'"),
        (["--wind", "5@x"], "argument --wind: expected SPEED or SPEED@DIR"),
        (["--wind", "fast"], "argument --wind: expected SPEED or SPEED@DIR"),
        (["--gusts", "-1"], "argument --gusts: must be >= 0, got '-1'"),
        (["--gps-noise", "nan"], "argument --gps-noise: expected a number in the scenario's "
                                 "units or with m / ft (e.g. 1.5 or 1.5m), got 'nan'"),
        (["--start-skew", "-1"], "argument --start-skew: must be >= 0, got '-1'"),
        (["--workers", "0"], "argument --workers: must be an integer >= 1, got '0'"),
        (["--seed", "-3"], "argument --seed: must be an integer >= 0, got '-3'"),
        (["--tolerance", "0"], "argument --tolerance: must be > 0, got '0'"),
    ]),
    "linkem": (["--listen", "127.0.0.1:0", "--forward", "127.0.0.1:9"], [
        (["--loss", "2"], "argument --loss: must be within [0, 1], got '2'"),
        (["--dup", "x"], "argument --dup: expected a finite number, got 'x'"),
        (["--delay", "5parsecs"], "--delay: expected e.g. 50ms±20ms, got '5parsecs'"),
        (["--delay", "1.2.3ms"], "--delay: expected e.g. 50ms±20ms, got '1.2.3ms'"),
        (["--listen", "nohost"], "--listen: expected HOST:PORT, got 'nohost'"),
        (["--forward", "h:\u00b2"], "--forward: expected HOST:PORT, got 'h:\u00b2'"),
        (["--seed", "1.5"], "argument --seed: expected an integer, got '1.5'"),
        (["--duration", "-1"], "argument --duration: must be > 0, got '-1'"),
    ]),
}
CASES = [(cmd, fixed, bad, text) for cmd, (fixed, cases) in CORPUS.items()
         for bad, text in cases]


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory):
    from planner.plan import plan_heuristic
    from planner.planjson import dumps_plan
    from salvo.scenario import load_scenario

    path = tmp_path_factory.mktemp("corpus") / "plan.json"
    path.write_text(dumps_plan(plan_heuristic(load_scenario(PAPER))))
    return path


@pytest.mark.parametrize("command, fixed, bad, text", CASES,
                         ids=[f"{c}{' '.join(b)}" for c, _, b, _ in CASES])
def test_malformed_option_is_one_line_and_exit_2(tmp_path, plan_file, command, fixed, bad,
                                                 text):
    argv = [command] + [a.format(plan=plan_file, tmp=tmp_path) for a in fixed + bad]
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main(argv)
    lines = err.getvalue().splitlines()
    assert code == 2, (argv, err.getvalue(), out.getvalue())
    assert len(lines) == 1, err.getvalue()
    assert lines[0].startswith(f"salvo {command}: error: "), lines[0]
    assert text.format(tmp=tmp_path) in lines[0], lines[0]
    assert "Traceback" not in err.getvalue() + out.getvalue()


def test_every_command_is_in_the_corpus():
    from harness.cli import COMMANDS

    assert set(CORPUS) == set(COMMANDS)


def test_help_still_exits_0():
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["check", "--help"]) == 0
    assert "SPEED@DIR" in out.getvalue() and "scenario's units" in out.getvalue()
