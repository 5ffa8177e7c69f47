"""MAVSDK client flow against one simulated vehicle; run as a subprocess by the test.

Usage: python mavsdk_flow.py PORT  — prints one line per step and exits 0 on success.
"""

from __future__ import annotations

import sys
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.telemetry import Telemetry


def step(text: str) -> None:
    print(text, flush=True)


def main(port: int, lat0: float, lon0: float) -> int:
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection(f"udpin://0.0.0.0:{port}")
    system = sdk.first_autopilot(10.0)
    if system is None:
        step("no autopilot")
        return 1
    step("connected")
    telemetry, action, mission = Telemetry(system), Action(system), Mission(system)
    end = time.monotonic() + 10
    p0 = telemetry.position()
    while p0.latitude_deg != p0.latitude_deg and time.monotonic() < end:  # NaN until data
        time.sleep(0.1)
        p0 = telemetry.position()
    step(f"position {p0.latitude_deg:.6f} {p0.longitude_deg:.6f}")
    # the Mission plugin uploads item 0 as mission seq 0, which ArduPilot keeps as home and
    # never flies (MISSION_CURRENT never names it): item 0 is a home placeholder, 1.. are flown
    items = [MissionItem(latitude_deg=lat0, longitude_deg=lon0, relative_altitude_m=0.0,
                         is_fly_through=True)]
    for k, (dn, de) in enumerate([(0.0, 0.0012), (0.0010, 0.0012), (0.0010, 0.0)]):
        items.append(MissionItem(latitude_deg=lat0 + dn, longitude_deg=lon0 + de,
                                 relative_altitude_m=30.0, speed_m_s=8.0 + 0.2 * k,
                                 is_fly_through=True, acceptance_radius_m=5.0))
    mission.upload_mission(MissionPlan(items))
    step("uploaded")
    end = time.monotonic() + 20
    while True:
        try:
            action.arm()
            break
        except Exception as exc:  # noqa: BLE001 - MAVSDK raises ActionError until healthy
            if time.monotonic() > end:
                step(f"arm failed: {exc}")
                return 1
            time.sleep(0.2)
    step("armed")
    mission.start_mission()
    step("started")
    seen = set()
    end = time.monotonic() + 60
    while time.monotonic() < end:
        prog = mission.mission_progress()
        seen.add(prog.current)
        if mission.is_mission_finished():
            settle = time.monotonic() + 2.0  # the last MISSION_CURRENT may trail the finish
            while prog.current != prog.total and time.monotonic() < settle:
                time.sleep(0.05)
                prog = mission.mission_progress()
                seen.add(prog.current)
            p1 = telemetry.position()
            moved = abs(p1.latitude_deg - p0.latitude_deg) + abs(p1.longitude_deg -
                                                                 p0.longitude_deg)
            missing = sorted(set(range(1, len(items))) - seen)  # every flown item current once
            step(f"finished progress {sorted(seen)} at {prog.current} of {prog.total} "
                 f"moved {moved:.6f}" + (f"; items never current: {missing}" if missing else ""))
            ok = (moved > 5e-4 and prog.total == len(items) and prog.current == prog.total
                  and not missing)
            return 0 if ok else 1
        time.sleep(0.1)
    step(f"not finished; progress seen {sorted(seen)}")
    return 1


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])))
