"""`salvo upload PLAN --connect A1=udpin:0.0.0.0:14550 ... [--backend pymavlink|mavsdk]
[--signing-key FILE]`: build the timed missions, upload them to all vehicles concurrently and
verify the read-back. With --signing-key every link is MAVLink 2 signed (key file forms, link
ids and timestamps: `salvo.signing`)."""

from __future__ import annotations

import argparse

from mavlink_bridge.cli_export import add_fence_storage_option, add_mission_options, build

BACKENDS = ("pymavlink", "mavsdk")


def configure(parser: argparse.ArgumentParser) -> None:
    add_mission_options(parser, release_default="+60")
    parser.add_argument("--connect", action="append", required=True, metavar="ID=URL",
                        help="aircraft id = connection (URL#SYSID when vehicles share a port); "
                             "repeat per aircraft")
    parser.add_argument("--backend", choices=BACKENDS, default="pymavlink")
    parser.add_argument("--heartbeat-timeout", type=float, default=10.0, metavar="S")
    parser.add_argument("--signing-key", default=None, metavar="FILE",
                        help="MAVLink 2 signing: FILE holds the 32-byte secret (raw or 64 hex "
                             "digits) or a passphrase (hashed as MAVProxy's 'signing setup'); "
                             "frames sent are signed, unsigned or badly signed ones dropped")
    parser.add_argument("--fence", action="store_true",
                        help="also upload the keep-outs as the vehicles' geofence (exclusion "
                             "polygons, the domain as inclusion), verify it and enable it")
    add_fence_storage_option(parser)


def open_fleet(args):
    """Fleet (or MAVSDK fleet) for the --connect options."""
    from mavlink_bridge.fleet import Fleet, parse_connect
    from salvo.errors import SalvoError
    from salvo.signing import load_signing_key

    endpoints = [parse_connect(c) for c in args.connect]
    key = None if args.signing_key is None else load_signing_key(args.signing_key)
    if args.backend == "mavsdk":
        from mavlink_bridge.mavsdk_backend import MavsdkFleet

        if key is not None:
            raise SalvoError("--signing-key: the mavsdk backend does not sign; use "
                             "--backend pymavlink")
        return MavsdkFleet(endpoints, heartbeat_timeout_s=args.heartbeat_timeout)
    return Fleet(endpoints, heartbeat_timeout_s=args.heartbeat_timeout, signing_key=key)


def upload(args):
    """Build, connect and upload; returns (plan, missions, open fleet)."""
    from salvo.errors import SalvoError

    if args.fence and args.backend == "mavsdk":
        raise SalvoError("--fence: the mavsdk backend does not upload fences; use --backend "
                         "pymavlink")
    plan, missions = build(args)
    fence_items = None
    if args.fence:  # built (and checked against the storage) before connecting
        from mavlink_bridge.cli_export import build_fence
        from mavlink_bridge.fence import fence_items as items_of

        fence = build_fence(args, plan)
        fence_items = items_of(fence, plan)
    fleet = open_fleet(args)
    try:
        results = fleet.upload({aid: missions[aid] for aid in fleet.channels})
        fences = fleet.upload_fence(fence_items) if fence_items is not None else {}
    except BaseException:
        fleet.close()
        raise
    for aid, r in results.items():
        print(f"{aid}: uploaded and verified {r.n_items} items in {r.duration_s:.2f} s "
              f"({r.attempts} transfers)")
    for aid, r in fences.items():
        print(f"{aid}: fence of {len(fence.polygons)} polygons ({r.n_items} vertices, "
              f"{fence.storage_bytes} bytes) uploaded, verified and enabled")
    return plan, missions, fleet


def run(args) -> int:
    _, _, fleet = upload(args)
    fleet.close()
    return 0
