"""Simulator: kinematic unicycle fixed-wing autopilots speaking MAVLink 2 over UDP.

Knows nothing of the planner: it reads the scenario's start poses and limits only.
Stages: `sim.vehicle` (unicycle truth, wind, GPS, compass), `sim.estimator` (filterpy EKF),
`sim.autopilot` (ArduPlane-like modes, mission executor, guidance, parameters; its parts
`sim.ap_params`, `sim.ap_mission`, `sim.ap_nav`, `sim.ap_loiter`, `sim.ap_guided`,
`sim.ap_speed`, `sim.ap_track`), `sim.link` (the MAVLink endpoint; its parts
`sim.link_frames`, `sim.link_telemetry`, `sim.link_mission`), `sim.world` (N vehicles on one
clock; the Python API `World`), `sim.cli` (`salvo sim`).
"""
