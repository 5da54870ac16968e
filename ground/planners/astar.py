"""A* (Hart, Nilsson, Raphael 1968) with the octile (8-connected) or Manhattan heuristic.

Both heuristics are admissible and consistent on their grids, so the path is shortest.
An unreachable goal raises ``NoPathError`` (PythonRobotics' A* "succeeds" with a
one-point path there; we do not). ``best_first`` is shared with Dijkstra and greedy
best-first search, which are the same loop with other weights.

This is the comparison's search, not the system's: the robots plan with
``models.grid_moves.astar`` (and its distance fields). It stays a loop of its own because
the comparison needs what that one does not have: the g/h weights that make it Dijkstra or
greedy best-first, 4-connectivity, and the count of expanded cells that the paper calls
the search space. The move rule and the heuristics are ``models.grid_moves``'.
"""

from __future__ import annotations

import heapq
import itertools

from ground.planners.base import PlanResult, backtrack, check_endpoints, manhattan, neighbours, no_path, octile, result

NAME = "A*"


def best_first(name: str, grid, start, goal, connectivity: int, g_weight: float, h_weight: float) -> PlanResult:
    occ, cell_m = grid.occupied, grid.cell_m
    check_endpoints(occ, start, goal, cell_m)
    h = octile if connectivity == 8 else manhattan
    tie = itertools.count()
    g = {start: 0.0}
    parent = {start: None}
    frontier = [(h_weight * h(start, goal), next(tie), start)]
    closed = set()
    while frontier:
        _, _, cell = heapq.heappop(frontier)
        if cell in closed:
            continue
        closed.add(cell)
        if cell == goal:
            return result(name, backtrack(parent, goal), cell_m, len(closed))
        for n, step in neighbours(occ, cell, connectivity):
            cost = g[cell] + step
            if n not in g or cost < g[n] - 1e-12:
                if n in closed and g_weight == 0.0:
                    continue
                g[n] = cost
                parent[n] = cell
                heapq.heappush(frontier, (g_weight * cost + h_weight * h(n, goal), next(tie), n))
    raise no_path(start, goal, cell_m)


def plan(grid, start, goal, connectivity: int = 4, rng=None) -> PlanResult:
    return best_first(NAME, grid, start, goal, connectivity, g_weight=1.0, h_weight=1.0)
