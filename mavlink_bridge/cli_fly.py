"""`salvo fly PLAN --connect ...`: upload, synchronized start, live progress per aircraft
(mission item from MISSION_CURRENT telemetry, time to the planned arrival)."""

from __future__ import annotations

import argparse

from mavlink_bridge import cli_upload
from salvo import cli_options as opt


def configure(parser: argparse.ArgumentParser) -> None:
    cli_upload.configure(parser)
    parser.add_argument("--timeout", type=opt.nonnegative, default=None, metavar="S",
                        help="stop watching this long after the planned arrival [s] (default "
                             "30)")


def run(args) -> int:
    import datetime as dt
    import time

    from rich.progress import BarColumn, Progress, TextColumn

    from mavlink_bridge.mission import mission_timing

    plan, missions, fleet = cli_upload.upload(args)
    with fleet:
        first = next(iter(missions.values()))
        report = fleet.start(release_by_command=first.dialect == "px4",
                             at_utc=first.release_utc if first.dialect == "px4" else None)
        print(f"started {len(missions)} vehicles, command skew {report.skew_s * 1e3:.1f} ms")
        arrival = max(first.release_utc.timestamp() + mission_timing(m, plan).implied_arrival_s
                      for m in missions.values())
        end = arrival + (30.0 if args.timeout is None else args.timeout)
        with Progress(TextColumn("{task.fields[aid]}"), BarColumn(),
                      TextColumn("{task.completed:.0f}/{task.total:.0f} {task.fields[note]}")
                      ) as bars:
            tasks = {aid: bars.add_task("", total=len(m.items) - 1, aid=aid, note="")
                     for aid, m in missions.items() if aid in fleet.channels}
            while time.time() < end:
                left = arrival - time.time()
                for aid, task in tasks.items():
                    seq = fleet.channels[aid].telemetry.mission_seq or 0
                    bars.update(task, completed=seq, note=f"arrival in {left:6.1f} s")
                if all(fleet.channels[a].telemetry.mission_seq == len(missions[a].items) - 1
                       for a in tasks) and left < 0:
                    break
                time.sleep(0.2)
        print(f"watched until {dt.datetime.now(dt.UTC).isoformat(timespec='seconds')}")
    return 0
