"""Optimal-control stage (issue 3): orbit OCP and multi-phase barycentric transit OCP.

Entry point: `optimize(heuristic_plan, *, time_limit_s=None) -> OptimalResult`; `table(plan)`
prints the paper's second table; `figures.write_figure(plan, out_dir, name)` draws the
paper's figures. Attributes are imported on first use, so `planner.ocp.figures` does not import
CasADi and `planner.ocp.optimize` does not import matplotlib.
"""

from __future__ import annotations

import importlib

__all__ = ["OptimalResult", "figures", "optimize", "table"]
_FROM_COORDINATE = {"OptimalResult", "optimize", "table"}


def __getattr__(name: str):
    if name in _FROM_COORDINATE:
        return getattr(importlib.import_module("planner.ocp.coordinate"), name)
    if name == "figures":
        return importlib.import_module("planner.ocp.figures")
    raise AttributeError(f"module 'planner.ocp' has no attribute {name!r}")
