"""Real ground-station clients against the simulator: MAVSDK and headless MAVProxy."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from salvo.geodesy import enu_to_geodetic
from sim.autopilot import Mode
from sim.world import World
from sim_helpers import free_base_port, wait_for

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent


def test_mavsdk_mission_flow(scenario):
    base = free_base_port(1)
    world = World.from_scenario(scenario, autopilot="ideal", seed=1, speedup=4.0,
                                base_port=base, vehicles=1)
    lat, lon, _ = enu_to_geodetic(scenario.origin, 0.0, 0.0, 0.0)
    try:
        world.start()
        out = subprocess.run([sys.executable, str(HERE / "mavsdk_flow.py"), str(base),
                              str(lat), str(lon)], capture_output=True, text=True, timeout=120)
    finally:
        world.stop()
    assert out.returncode == 0, out.stdout + out.stderr[-2000:]
    assert "finished" in out.stdout
    ap = world.vehicles[0].autopilot
    assert ap.mode == Mode.AUTO and ap.armed
    assert world.links[0].stats.ignored == 0


def _waypoints_file(scenario, path: Path) -> None:
    lines = ["QGC WPL 110"]
    pts = [(0.0, 0.0, 0.0), (150.0, 20.0, 30.0), (150.0, 150.0, 30.0), (30.0, 150.0, 30.0)]
    for seq, (e, n, alt) in enumerate(pts):
        lat, lon, _ = enu_to_geodetic(scenario.origin, e, n, 0.0)
        frame = 0 if seq == 0 else 3
        lines.append(f"{seq}\t{int(seq == 0)}\t{frame}\t16\t0\t5\t0\t0\t{lat:.8f}\t{lon:.8f}"
                     f"\t{alt}\t1")
    path.write_text("\n".join(lines) + "\n")


def test_mavproxy_headless_loads_arms_and_flies_auto(scenario, tmp_path):
    base = free_base_port(1)
    world = World.from_scenario(scenario, seed=1, speedup=2.0, base_port=base, vehicles=1,
                                autopilot="ideal")
    wps = tmp_path / "m.waypoints"
    _waypoints_file(scenario, wps)
    ap = world.vehicles[0].autopilot
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    world.start()
    proc = subprocess.Popen(
        ["timeout", "90", str(BIN / "mavproxy.py"), f"--master=udpin:127.0.0.1:{base}",
         "--source-system=250", "--cmd=set heartbeat 1", "--default-modules=wp,param,mode,arm,"
         "cmdlong,ftp", "--state-basedir", str(tmp_path), "--logfile", str(tmp_path / "mp.tlog")],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=tmp_path, env=env)

    def say(cmd: str) -> None:
        proc.stdin.write(cmd + "\n")
        proc.stdin.flush()

    try:
        wait_for(lambda: world.links[0].stats.received > 0, 30, "MAVProxy traffic",
                 seen=lambda: world.links[0].stats.received, want="> 0 frames")
        wait_for(lambda: ap.estimator_ok, 30, "estimator convergence")
        say(f"wp load {wps}")
        wait_for(lambda: len(ap.mission.items) == 4, 30, "mission upload from MAVProxy",
                 seen=lambda: len(ap.mission.items), want="4 items")
        say("arm throttle")
        wait_for(lambda: ap.armed, 30, "arming by MAVProxy")
        say("mode AUTO")
        wait_for(lambda: ap.mode == Mode.AUTO, 30, "AUTO from MAVProxy",
                 seen=lambda: ap.mode, want="AUTO")
        wait_for(lambda: ap.current >= 2, 60, "mission progress",
                 seen=lambda: ap.current, want="current item >= 2")
        say("wp list")
        time.sleep(1.0)
        say("disarm")
        wait_for(lambda: not ap.armed, 30, "disarm by MAVProxy")
    finally:
        say("exit")
        try:
            out, _ = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        world.stop()
    assert "Saved 4 waypoints" in out or "Loaded 4 waypoints" in out or "Sent all" in out, out
    assert world.links[0].stats.ignored == 0, out


@pytest.mark.slow
def test_mavsdk_three_vehicles(scenario):
    base = free_base_port(3)
    world = World.from_scenario(scenario, autopilot="ideal", seed=1, speedup=4.0, base_port=base)
    lat, lon, _ = enu_to_geodetic(scenario.origin, 0.0, 0.0, 0.0)
    world.start()
    try:
        procs = [subprocess.Popen([sys.executable, str(HERE / "mavsdk_flow.py"), str(base + i),
                                   str(lat), str(lon)], stdout=subprocess.PIPE, text=True)
                 for i in range(3)]
        outs = [p.communicate(timeout=150)[0] for p in procs]
    finally:
        world.stop()
    assert all(p.returncode == 0 for p in procs), outs
