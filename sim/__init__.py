"""Simulator: kinematic unicycle fixed-wing autopilots speaking MAVLink 2 over UDP.

Knows nothing of the planner: it reads the scenario's start poses and limits only.
Stages: `sim.vehicle` (unicycle truth, wind, GPS, compass), `sim.estimator` (filterpy EKF),
`sim.autopilot` (ArduPlane-like modes, mission executor, guidance, parameters), `sim.link`
(the MAVLink endpoint), `sim.world` (N vehicles on one clock; the Python API `World`),
`sim.cli` (`salvo sim`).
"""
