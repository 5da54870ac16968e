"""Dijkstra's algorithm (Dijkstra 1959): shortest path by metric step cost."""

from __future__ import annotations

from ground.planners.base import PlanResult
from ground.planners.astar import best_first

NAME = "Dijkstra"


def plan(grid, start, goal, connectivity: int = 4, rng=None) -> PlanResult:
    return best_first(NAME, grid, start, goal, connectivity, g_weight=1.0, h_weight=0.0)
