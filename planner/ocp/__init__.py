"""Optimal-control stage (issue 3): orbit OCP and multi-phase barycentric transit OCP.

Entry point: `optimize(heuristic_plan, *, time_limit_s=None) -> OptimalResult`; `table(plan)`
prints the paper's second table; `figures.write_figures(plan, out_dir)` draws the paper's
figures (matplotlib is imported only when called).
"""

from planner.ocp import figures
from planner.ocp.coordinate import OptimalResult, optimize, table

__all__ = ["OptimalResult", "figures", "optimize", "table"]
