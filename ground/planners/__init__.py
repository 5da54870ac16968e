"""Classical grid planners with one interface, for the planner comparison (paper 001_*).

Each module holds one planner with ``plan(grid, start_rc, goal_rc, ...) -> PlanResult``
and a ``NAME``; ``PLANNERS`` maps names to their ``plan`` functions so a benchmark table
is a loop. Unreachable goals raise ``models.errors.NoPathError`` -- never a fake path.
"""

from __future__ import annotations

from ground.planners import astar, bfs, dfs, dijkstra, greedy, rrt, rrt_connect, rrt_star
from ground.planners.base import PlanResult

PLANNERS = {m.NAME: m.plan for m in (dfs, bfs, dijkstra, astar, greedy, rrt, rrt_connect, rrt_star)}

__all__ = ["PLANNERS", "PlanResult"]
