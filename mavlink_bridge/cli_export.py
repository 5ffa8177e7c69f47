"""`salvo export PLAN --format waypoints|plan|stream|geojson|kml -o DIR`: one file per aircraft
(waypoints, plan, stream) or one for the whole plan (geojson, kml: `plan.geojson`, `plan.kml`),
written atomically; mission formats print the timing error each mission implies against the
plan. `.plan` files carry the keep-outs as QGroundControl geofence polygons (`--no-fence`:
leave the geofence empty)."""

from __future__ import annotations

import argparse
import datetime as dt

from salvo.errors import SalvoError

FORMATS = {"waypoints": ".waypoints", "plan": ".plan", "stream": ".stream.csv",
           "geojson": ".geojson", "kml": ".kml"}


def parse_release(text: str) -> dt.datetime:
    """``2025-05-01T12:00:00Z`` (ISO, timezone required) or ``+SECONDS`` from now, rounded up
    to a whole second → aware UTC datetime."""
    if text.startswith("+"):
        try:
            ahead = float(text[1:])
        except ValueError:
            raise SalvoError(f"--release {text!r}: expected +SECONDS") from None
        now = dt.datetime.now(dt.UTC) + dt.timedelta(seconds=ahead)
        return now.replace(microsecond=0) + dt.timedelta(seconds=1)
    try:
        when = dt.datetime.fromisoformat(text)
    except ValueError:
        raise SalvoError(f"--release {text!r}: not an ISO date-time") from None
    if when.tzinfo is None:
        raise SalvoError(f"--release {text!r}: give a timezone, e.g. {text}Z")
    return when.astimezone(dt.UTC)


def add_mission_options(parser: argparse.ArgumentParser, *, release_default: str | None):
    """Options shared by export, upload and fly."""
    parser.add_argument("plan", metavar="PLAN", help="plan.json written by `salvo plan`")
    parser.add_argument("--dialect", choices=("ardupilot", "px4", "generic"),
                        default="ardupilot", help="mission item layout (default ardupilot)")
    parser.add_argument("--release", default=release_default,
                        help="release epoch: ISO UTC time or +SECONDS from now"
                             + (f" (default {release_default})" if release_default else ""))


def add_fence_storage_option(parser: argparse.ArgumentParser) -> None:
    """--fence-storage BYTES, shared by export, upload and fly."""
    from mavlink_bridge.fence import FENCE_STORAGE_BYTES

    parser.add_argument("--fence-storage", type=int, default=FENCE_STORAGE_BYTES,
                        metavar="BYTES",
                        help="fence storage of the autopilot (default "
                             f"{FENCE_STORAGE_BYTES}: ArduPlane on a 16 KB board; with an SD "
                             "card BRD_SD_FENCE × 1024)")


def build_fence(args, plan):
    """The plan's fence for --fence-storage (FenceError if it does not fit)."""
    from mavlink_bridge.fence import build_fence as build

    if args.fence_storage < 10:
        raise SalvoError(f"--fence-storage: expected a byte count >= 10, got "
                         f"{args.fence_storage}")
    return build(plan, storage_capacity_bytes=args.fence_storage)


def configure(parser: argparse.ArgumentParser) -> None:
    add_mission_options(parser, release_default=None)
    # checked in run (not argparse choices), so an unknown format is one line and exit 2
    parser.add_argument("--format", required=True, metavar="|".join(FORMATS))
    parser.add_argument("-o", "--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--rate", type=float, default=10.0, help="stream rate [Hz]")
    parser.add_argument("--stream", choices=("position", "velocity"), default="position",
                        help="setpoint kind of --format stream")
    parser.add_argument("--no-fence", action="store_true",
                        help="--format plan: leave the geofence empty")
    add_fence_storage_option(parser)


def build(args):
    """Plan and missions from the shared options; prints each aircraft's timing error."""
    from mavlink_bridge.mission import build_missions, mission_timing
    from salvo.planfile import load_plan

    plan = load_plan(args.plan)
    if args.release is None:
        raise SalvoError("--release is required for mission formats (e.g. "
                         "--release 2025-05-01T12:00:00Z)")
    missions = build_missions(plan, release_utc=parse_release(args.release),
                              dialect=args.dialect)
    for m in missions.values():
        r = mission_timing(m, plan)
        print(f"{m.aircraft_id}: {len(m.items)} items, {r.n_waypoints} legs, arrival "
              f"{r.planned_arrival_s:.3f} s, mission timing error {r.error_s * 1e3:+.3f} ms")
    return plan, missions


def run(args) -> int:
    from pathlib import Path

    from mavlink_bridge import files

    if args.format not in FORMATS:
        raise SalvoError(f"--format {args.format!r}: unknown (expected one of "
                         f"{', '.join(FORMATS)})")
    out = Path(args.out)
    if args.format in ("geojson", "kml"):
        from mavlink_bridge.gis import geojson_text, kml_text
        from salvo.planfile import load_plan

        plan = load_plan(args.plan)
        text = geojson_text(plan) if args.format == "geojson" else kml_text(plan)
        print(files.write_atomic(out / f"plan{FORMATS[args.format]}", text))
        return 0
    if args.format == "stream":
        from mavlink_bridge.stream import build_streams
        from salvo.planfile import load_plan

        for aid, s in build_streams(load_plan(args.plan), rate_hz=args.rate,
                                    kind=args.stream).items():
            print(files.write_stream(out / f"{aid}{FORMATS['stream']}", s))
        return 0
    plan, missions = build(args)
    geofence = None
    if args.format == "plan" and not args.no_fence and plan.geometry is not None:
        from mavlink_bridge.fence import qgc_geofence

        fence = build_fence(args, plan)
        geofence = qgc_geofence(fence, plan)
        print(f"geofence: {len(fence.polygons)} polygons, {fence.n_vertices} vertices, "
              f"{fence.storage_bytes}/{fence.storage_capacity_bytes} bytes")
    for aid, m in missions.items():
        path = out / f"{aid}{FORMATS[args.format]}"
        if args.format == "waypoints":
            files.write_waypoints(path, m.items)
        else:
            files.write_plan_file(path, m.items, dialect=m.dialect, geofence=geofence)
        print(path)
    return 0
