"""The sampled state history of one aircraft: the one record every stage that samples a path
shares — planned (plan file, planner), initial guess and solution (optimal stage), flown
(telemetry as the ground sees it) and true (simulator)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class StateHistory:
    """Arrays (N,) in time order: t_s [s] (from the common release, or the stage's own start
    where it says so), x_m, y_m [m] local east/north of the scenario origin, heading_rad [rad,
    mathematical: 0 = east, counter-clockwise; unwrapped where the stage says so]. A stage that
    knows more (speeds, turn rate, controls, phase) extends the record with its own arrays."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray

    @property
    def xy_m(self) -> np.ndarray:
        """(N, 2) positions [m]."""
        return np.column_stack([self.x_m, self.y_m])

    def __len__(self) -> int:
        return len(self.t_s)
