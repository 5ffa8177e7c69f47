"""Helpers for the simulator tests: free UDP ports, mission items, waits."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from harness.closedloop import free_udp_ports
from salvo.geodesy import deg_e7, enu_to_geodetic
from salvo.missionitem import MissionItem, mavlink
from sim.world import World

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "paper_strike.toml"


def free_base_port(n: int) -> int:
    """A base port with n consecutive UDP ports free on loopback (the harness's own probe)."""
    return free_udp_ports(n)


def quiet_world(scenario, **kw) -> World:
    """A world without sockets, as fast as possible, noise-free sensors, flying salvo's
    idealised autopilot, whose semantics these tests check (kw override: the ArduPlane model's
    tests pass autopilot="arduplane")."""
    opts = dict(seed=3, speedup=math.inf, telemetry=False, gps_noise_m=0.0,
                gps_latency_s=0.0, heading_noise_rad=0.0, autopilot="ideal")
    opts.update(kw)
    return World.from_scenario(scenario, **opts)


def fit_circle(x, y) -> tuple[float, float, float]:
    """Least-squares circle (cx, cy, r) through the points."""
    a = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    cx, cy, c = np.linalg.lstsq(a, x * x + y * y, rcond=None)[0]
    return float(cx), float(cy), math.sqrt(c + cx * cx + cy * cy)


def waypoint(sc, seq: int, east: float, north: float, *, radius: float = 2.0,
             command: int = mavlink.MAV_CMD_NAV_WAYPOINT, p1: float = 0.0, p3: float = 0.0,
             alt: float = 30.0) -> MissionItem:
    """A global relative-altitude item at local (east, north) [m]."""
    lat, lon, _ = enu_to_geodetic(sc.origin, east, north, 0.0)
    return MissionItem(seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, param1=p1,
                       param2=radius, param3=p3, x=deg_e7(lat), y=deg_e7(lon), z=alt)


def home_item() -> MissionItem:
    return MissionItem(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT)


def speed_item(seq: int, speed: float, *, ground: bool = True) -> MissionItem:
    return MissionItem(seq, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED,
                       param1=1.0 if ground else 0.0, param2=speed, param3=-1.0)


def wait_for(pred, timeout: float, what: str, *, seen=None, want: str = ""):
    """Poll pred() until truthy (returned); after timeout wall seconds fail, naming what was
    awaited, the target `want` and the value `seen()` last read."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(0.01)
    detail = f": want {want}, got {seen()!r}" if seen is not None else f" (last {value!r})"
    raise AssertionError(f"timed out after {timeout} s waiting for {what}{detail}")


def ang_close(a: float, b: float, tol: float) -> bool:
    return abs(math.remainder(a - b, 2 * math.pi)) <= tol


class Gcs:
    """A pymavlink ground station on udpin:127.0.0.1:port talking to one sysid."""

    def __init__(self, port: int, sysid: int = 1):
        from pymavlink import mavutil

        self.sysid = sysid
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                               source_component=190)
        self.mav = self.conn.mav

    def close(self) -> None:
        self.conn.close()

    def recv(self, kind, timeout: float = 5.0, cond=None):
        """Next message of a type (or list of types) from our vehicle, or fail."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.conn.recv_match(type=kind, blocking=True, timeout=0.2)
            if m is None or m.get_srcSystem() != self.sysid:
                continue
            if cond is None or cond(m):
                return m
        raise AssertionError(f"no {kind} from sysid {self.sysid} within {timeout} s")

    def heartbeat(self, timeout: float = 5.0):
        return self.recv("HEARTBEAT", timeout)

    def command(self, command: int, *params: float, timeout: float = 5.0):
        """COMMAND_LONG; return the matching COMMAND_ACK's result."""
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.sysid, 1, command, 0, *p)
        ack = self.recv("COMMAND_ACK", timeout, lambda m: m.command == command)
        return ack.result

    def upload(self, items, mission_type: int = 0, timeout: float = 5.0) -> int:
        """Full mission upload; return the MISSION_ACK type."""
        from salvo.missionitem import mission_item_message

        self.mav.mission_count_send(self.sysid, 1, len(items), mission_type)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout)
            if m.get_type() == "MISSION_ACK":
                return m.type
            self.mav.send(mission_item_message(items[m.seq], self.sysid, 1))
        raise AssertionError("upload did not finish")

    def download(self, mission_type: int = 0, timeout: float = 5.0):
        """Full mission download as MissionItem records (no final ACK, like MAVProxy)."""
        from salvo.missionitem import mission_item_from_message

        self.mav.mission_request_list_send(self.sysid, 1, mission_type)
        count = self.recv("MISSION_COUNT", timeout).count
        out = []
        for seq in range(count):
            self.mav.mission_request_int_send(self.sysid, 1, seq, mission_type)
            m = self.recv("MISSION_ITEM_INT", timeout, lambda m, s=seq: m.seq == s)
            out.append(mission_item_from_message(m))
        return out
