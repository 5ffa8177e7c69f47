"""The plan record: what the planner hands from stage to stage (heuristic → optimal) and to
the plan-file writer. SI units, scenario x/y frame in metres."""

from __future__ import annotations

from dataclasses import dataclass, field

from planner.corridor import Corridor
from planner.dubins import Seed
from planner.mesh import Mesh
from planner.schedule import Schedule, Slot
from planner.trajectory import Trajectory
from salvo.scenario import Aircraft, Scenario


@dataclass(frozen=True, eq=False)
class AircraftPlan:
    """Everything planned for one aircraft (SI units, scenario x/y frame in metres)."""

    aircraft: Aircraft
    corridor: Corridor
    seed: Seed
    slot: Slot
    trajectory: Trajectory


@dataclass(frozen=True, eq=False)
class Plan:
    """A plan for all aircraft; stage "seed" (heuristic) or "optimal" (after planner.ocp).

    status: "ok", or why the optimal stage fell back/failed (see planner.ocp).
    timings_s: wall time per pipeline stage [s].
    """

    scenario: Scenario
    mesh: Mesh
    stage: str
    schedule: Schedule
    aircraft: tuple[AircraftPlan, ...]
    status: str = "ok"
    timings_s: dict = field(default_factory=dict)

    @property
    def arrival_time_s(self) -> float:
        return self.schedule.arrival_time_s
