"""`salvo` command line: one subcommand per job; bad input is one line on stderr, exit code 2."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import NoReturn

from salvo.errors import SalvoError

#: subcommand → module defining `configure(parser)` and `run(args) -> int`.
#: Only the module of the command given is imported (the others' start-up, e.g. linkem's,
#: cost `salvo plan` a second); modules import their heavy dependencies inside `run`.
COMMANDS = {
    "plan": ("planner.cli", "plan coordinated trajectories for a scenario"),
    "export": ("mavlink_bridge.cli_export", "write missions / setpoint streams to files"),
    "upload": ("mavlink_bridge.cli_upload", "upload missions over MAVLink and verify them"),
    "fly": ("mavlink_bridge.cli_fly", "upload, start all vehicles together, watch progress"),
    "sim": ("sim.cli", "run simulated MAVLink fixed-wing vehicles"),
    "check": ("harness.check_cli", "plan, fly in the simulator and judge simultaneous arrival"),
    "montecarlo": ("harness.montecarlo_cli", "randomised closed-loop checks"),
    "linkem": ("harness.linkem", "UDP relay with loss, duplication, reordering, delay"),
}


def _module(name: str):
    """The command's module, or None when it is not built yet."""
    module = COMMANDS[name][0]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            return None
        raise


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line (`salvo CMD: error: ...`) and exit 2,
    as every other salvo error; subcommand parsers are of the same class."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; only the subcommand named in argv (if any) is configured in full."""
    args = sys.argv[1:] if argv is None else argv
    chosen = next((a for a in args if not a.startswith("-")), None)
    parser = OneLineParser(prog="salvo", description=__doc__.split(":")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        mod = _module(name) if name == chosen else None
        if name == chosen and mod is None:
            continue  # not built yet: argparse says "invalid choice"
        p = sub.add_parser(name, help=help_text, description=help_text)
        if mod is not None:
            mod.configure(p)
            p.set_defaults(_run=mod.run, _parser=p, _quick=getattr(mod, "QUICK_EXIT", False))
    return parser


#: OpenBLAS threads per process (numpy's and CasADi's; a user's OPENBLAS_NUM_THREADS wins):
#: salvo works in parallel by processes (a solve or a figure each) on small matrices, and
#: OpenBLAS's idle threads spin for a while after every call, on a 2-CPU machine taking the
#: CPU from those processes (a fresh paper_strike plan: 0.1 s of its 1.9 s of CPU, perf)
BLAS_THREADS = "1"
#: exit code when stdout's reader has gone: the shell's for a process killed by SIGPIPE
_EPIPE = 128 + 13


def main(argv: list[str] | None = None) -> int:
    """Run the command argv (default sys.argv[1:]) names; its exit code."""
    return _run(argv)[0]


def console() -> NoReturn:
    """The `salvo` executable: `main`, then exit. A command whose module sets QUICK_EXIT
    (every file it writes written and closed, every process it started waited for, nothing
    left for atexit) exits without tearing the interpreter down once stdout and stderr are
    flushed: freeing numpy's, CasADi's and shapely's modules took 25 ms of a 0.24 s
    `salvo plan --seed-only --no-figures` (measured, alternating)."""
    code, quick = _run(None)
    if not quick:
        sys.exit(code)
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        code = _EPIPE
    sys.stderr.flush()
    os._exit(code)


def _run(argv: list[str] | None) -> tuple[int, bool]:
    """(exit code, whether the command allows a quick exit)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", BLAS_THREADS)  # before numpy, CasADi load
    parser = build_parser(argv)
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:  # named by the subcommand, not by `salvo`
            args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # --help (0) or a malformed option (2, one line printed)
        return int(exc.code or 0), False
    try:
        code = args._run(args)
    except SalvoError as exc:
        print(f"salvo {args.command}: error: {exc}", file=sys.stderr)
        return 2, args._quick
    except KeyboardInterrupt:
        print(f"salvo {args.command}: interrupted", file=sys.stderr)
        return 130, False
    except BrokenPipeError:  # stdout's reader is gone (`| head`): stop as if by SIGPIPE
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to it
        return _EPIPE, False
    return int(code or 0), args._quick


if __name__ == "__main__":
    console()
