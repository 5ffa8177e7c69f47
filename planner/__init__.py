"""Planner: scenario → mesh → corridor → funnel → Dubins seed → schedule → (optimal) trajectory → plan.

Knows nothing of MAVLink; every length is metres, time seconds, angle radians.
"""
