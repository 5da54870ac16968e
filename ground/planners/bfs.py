"""Breadth-first search: fewest moves (the shortest path on a 4-connected grid)."""

from __future__ import annotations

from collections import deque

from ground.planners.base import PlanResult, backtrack, check_endpoints, neighbours, no_path, result

NAME = "BFS"


def plan(grid, start, goal, connectivity: int = 4, rng=None) -> PlanResult:
    occ, cell_m = grid.occupied, grid.cell_m
    check_endpoints(occ, start, goal, cell_m)
    parent = {start: None}
    queue = deque([start])
    expanded = 0
    while queue:
        cell = queue.popleft()
        expanded += 1
        if cell == goal:
            return result(NAME, backtrack(parent, goal), cell_m, expanded)
        for n, _ in neighbours(occ, cell, connectivity):
            if n not in parent:
                parent[n] = cell
                queue.append(n)
    raise no_path(start, goal, cell_m)
