"""Depth-first search (iterative, neighbours in N, E, S, W[, diagonals] order).

Finds *a* path, usually far from the shortest; the paper's table lists it as a baseline.
"""

from __future__ import annotations

from ground.planners.base import PlanResult, backtrack, check_endpoints, neighbours, no_path, result

NAME = "DFS"


def plan(grid, start, goal, connectivity: int = 4, rng=None) -> PlanResult:
    occ, cell_m = grid.occupied, grid.cell_m
    check_endpoints(occ, start, goal, cell_m)
    parent = {start: None}
    stack = [start]
    visited = 0
    while stack:
        cell = stack.pop()
        visited += 1
        if cell == goal:
            return result(NAME, backtrack(parent, goal), cell_m, visited)
        for n, _ in reversed(neighbours(occ, cell, connectivity)):
            if n not in parent:
                parent[n] = cell
                stack.append(n)
    raise no_path(start, goal, cell_m)
