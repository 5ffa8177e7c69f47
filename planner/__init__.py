"""Planner: scenario → mesh → corridor → funnel → seed → schedule → trajectory → plan.

Knows nothing of MAVLink; every length is metres, time seconds, angle radians.
"""
