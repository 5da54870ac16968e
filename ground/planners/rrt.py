"""Rapidly-exploring random tree (LaValle 1998) on the grid, with goal bias.

Seeded by ``rng`` (a numpy Generator); gives up with ``NoPathError`` after
``max_iterations`` samples.
"""

from __future__ import annotations

import numpy as np

from ground.planners.base import PlanResult, check_endpoints, no_path
from ground.planners.sampling import chain, nearest, sample_free, segment_free, steer

NAME = "RRT"


def plan(grid, start, goal, connectivity: int = 4, rng=None, step_cells: float = 3.0, goal_bias: float = 0.1,
         max_iterations: int = 5000) -> PlanResult:
    occ, cell_m = grid.occupied, grid.cell_m
    check_endpoints(occ, start, goal, cell_m)
    rng = rng or np.random.default_rng(0)
    free_cells = np.argwhere(~occ)
    nodes, parent = [start], [-1]
    for _ in range(max_iterations):
        target = goal if rng.random() < goal_bias else sample_free(occ, rng, free_cells)
        i = nearest(nodes, target)
        new = steer(nodes[i], target, step_cells)
        if new in nodes or not segment_free(occ, nodes[i], new):
            continue
        nodes.append(new)
        parent.append(i)
        if new == goal or (steer(new, goal, step_cells) == goal and segment_free(occ, new, goal)):
            if new != goal:
                nodes.append(goal)
                parent.append(len(nodes) - 2)
            path, k = [], len(nodes) - 1
            while k >= 0:
                path.append(nodes[k])
                k = parent[k]
            return chain(NAME, path[::-1], cell_m, len(nodes))
    raise no_path(start, goal, cell_m)
