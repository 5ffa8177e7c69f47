"""`salvo fly PLAN --connect ...`: upload, synchronized start, live progress per aircraft
(mission item from MISSION_CURRENT telemetry, time to the planned arrival).

`--ground-timed` flies ArduPlane as it is (`mavlink_bridge.ground_timing`, what `salvo check
--autopilot arduplane` runs in the loop): transit-only missions, the vehicles armed in GUIDED
and held on circles through their start poses, released into AUTO there at the common epoch,
and kept on time by the schedule keeper's airspeed commands until after the arrival; with
`--stream` no mission is uploaded and each vehicle is released along a GUIDED target moved on
its path (`mavlink_bridge.carrot`). Its clock
is this computer's UTC: each vehicle's GLOBAL_POSITION_INT time_boot is put on it with its
SYSTEM_TIME, less the vehicle's UTC offset from ours (on ArduPlane SITL 1.8–3.2 s, different per
instance: its GPS clock starts at a whole second and stands still until the first connection;
releases timed off the vehicles' own UTC were 1.3–3.0 s early at the start poses). Positions
are asked for at 10 Hz (ArduPlane streams them at 1 Hz unless told)."""

from __future__ import annotations

import argparse

from mavlink_bridge import cli_upload
from salvo import cli_options as opt

#: message rates `--ground-timed` asks each vehicle for (SET_MESSAGE_INTERVAL) [Hz]
STREAM_RATES_HZ = {33: 10.0, 2: 1.0, 168: 1.0}  # GLOBAL_POSITION_INT, SYSTEM_TIME, WIND


def configure(parser: argparse.ArgumentParser) -> None:
    cli_upload.configure(parser)
    parser.add_argument("--timeout", type=opt.nonnegative, default=None, metavar="S",
                        help="stop watching this long after the planned arrival [s] (default "
                             "30)")
    parser.add_argument("--ground-timed", action="store_true",
                        help="ArduPlane as it is: hold on circles through the start poses, "
                             "release into AUTO there from the ground and keep the schedule "
                             "with airspeed commands (DO_CHANGE_SPEED) at 2 Hz")
    parser.add_argument("--stream", action="store_true",
                        help="with --ground-timed: no mission; after the hold each vehicle "
                             "follows its path as a GUIDED target moved along it "
                             "(DO_REPOSITION at 5 Hz), the airspeed commanded as above")


def run(args) -> int:
    import datetime as dt
    import time

    from rich.progress import BarColumn, Progress, TextColumn

    from mavlink_bridge.mission import mission_timing

    if args.ground_timed:
        return run_ground_timed(args)
    if args.stream:
        from salvo.errors import SalvoError

        raise SalvoError("--stream: needs --ground-timed (ArduPlane's stream flies from the "
                         "holding)")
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


def run_ground_timed(args) -> int:
    """`salvo fly --ground-timed` (see the module docstring)."""
    import time

    from mavlink_bridge.fleet import Fleet, parse_connect
    from mavlink_bridge.ground_timing import (
        check_real_time,
        clock_mark,
        host_clock_offset_s,
        prepare,
    )
    from mavlink_bridge.mission import build_transit_mission, ground_timed_waypoints
    from mavlink_bridge.protocol import command
    from mavlink_bridge.wire import mavlink
    from salvo.errors import SalvoError
    from salvo.planfile import load_plan
    from salvo.signing import load_signing_key

    if args.backend != "pymavlink":
        raise SalvoError("--ground-timed: needs --backend pymavlink")
    plan = load_plan(args.plan)
    key = None if args.signing_key is None else load_signing_key(args.signing_key)
    with Fleet([parse_connect(c) for c in args.connect],
               heartbeat_timeout_s=args.heartbeat_timeout, signing_key=key) as fleet:
        # ArduPlane streams GLOBAL_POSITION_INT at SRn_POSITION (1 Hz by default) unless asked:
        # the keeper ticks on positions (2 Hz), so ask for 10 Hz, and SYSTEM_TIME / WIND at 1 Hz
        for aid, ch in fleet.channels.items():
            for msg_id, hz in STREAM_RATES_HZ.items():
                command(ch, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / hz),
                        aircraft_id=aid)
        if not args.stream:
            fleet.upload({aid: build_transit_mission(plan, aid, **ground_timed_waypoints(plan))
                          for aid in fleet.channels})
        fleet.start(mode="GUIDED", release_by_command=False)
        deadline = time.monotonic() + 10.0
        while any(ch.telemetry.boot_to_unix_s is None or ch.telemetry.clock_offset_s is None
                  for ch in fleet.channels.values()):
            if time.monotonic() > deadline:
                raise SalvoError("--ground-timed: no SYSTEM_TIME from every vehicle in 10 s")
            time.sleep(0.05)
        offsets = {aid: host_clock_offset_s(ch.telemetry) for aid, ch in fleet.channels.items()}
        marks = {aid: clock_mark(ch.telemetry) for aid, ch in fleet.channels.items()}
        timed = prepare(fleet, plan, clock=time.time, time_offsets_s=offsets,
                        stream=args.stream)
        check_real_time(marks, {aid: ch.telemetry for aid, ch in fleet.channels.items()})
        print(f"release epoch {timed.epoch_s:.1f} (UTC s), in {timed.epoch_s - time.time():.1f} s; "
              + ", ".join(f"{aid} exits its hold at +{t - timed.epoch_s:.1f} s "
                          f"after {timed.laps[aid]} laps" for aid, t in timed.releases_s.items()))
        end = timed.epoch_s + plan.arrival_time_s + (30.0 if args.timeout is None
                                                     else args.timeout)
        thread = timed.keeper.start(end)
        while thread.is_alive():
            thread.join(timeout=2.0)
            now = time.time()
            print(f"t {now - timed.epoch_s:+7.1f} s  " + "  ".join(
                f"{aid} {'silent' if v.silent else f'{v.last.error_s:+.2f} s'}"
                for aid, v in timed.keeper.vehicles.items() if v.last is not None))
        for event in timed.keeper.events:
            print(event)
    return 0
