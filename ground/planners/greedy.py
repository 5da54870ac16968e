"""Greedy best-first search: expands the cell closest to the goal by the heuristic only.

Fast and small search space, but the path is not guaranteed shortest.
"""

from __future__ import annotations

from ground.planners.astar import best_first
from ground.planners.base import PlanResult

NAME = "Greedy best-first"


def plan(grid, start, goal, connectivity: int = 4, rng=None) -> PlanResult:
    return best_first(NAME, grid, start, goal, connectivity, g_weight=0.0, h_weight=1.0)
