"""Simulator: kinematic unicycle fixed-wing autopilots speaking MAVLink 2 over UDP.

Knows nothing of the planner: it reads the scenario's start poses and limits only.
"""
