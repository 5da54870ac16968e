"""RRT* (Karaman and Frazzoli 2011): RRT that picks the cheapest parent among near nodes
and rewires them through each new node, so the path shortens as samples accumulate.

Runs ``iterations`` samples (it keeps improving after the first solution) and returns
the cheapest path to the goal found; ``NoPathError`` if none was.
"""

from __future__ import annotations


import numpy as np

from ground.planners.base import PlanResult, check_endpoints, no_path
from ground.planners.sampling import chain, sample_free, segment_free, steer

NAME = "RRT*"


def plan(grid, start, goal, connectivity: int = 4, rng=None, step_cells: float = 3.0, goal_bias: float = 0.1,
         iterations: int = 1500, radius_cells: float = 5.0) -> PlanResult:
    occ, cell_m = grid.occupied, grid.cell_m
    check_endpoints(occ, start, goal, cell_m)
    rng = rng or np.random.default_rng(0)
    free_cells = np.argwhere(~occ)
    nodes, parent, cost = [start], [-1], [0.0]
    index = {start: 0}
    for _ in range(iterations):
        target = goal if rng.random() < goal_bias else sample_free(occ, rng, free_cells)
        arr = np.asarray(nodes, dtype=float)
        d2 = (arr[:, 0] - target[0]) ** 2 + (arr[:, 1] - target[1]) ** 2
        new = steer(nodes[int(np.argmin(d2))], target, step_cells)
        if new in index:
            continue
        dist = np.hypot(arr[:, 0] - new[0], arr[:, 1] - new[1])
        near = [int(i) for i in np.nonzero(dist <= radius_cells)[0] if segment_free(occ, nodes[int(i)], new)]
        if not near:
            continue
        best = min(near, key=lambda i: cost[i] + dist[i])
        nodes.append(new)
        parent.append(best)
        cost.append(cost[best] + float(dist[best]))
        k = len(nodes) - 1
        index[new] = k
        for i in near:  # rewire
            if cost[k] + dist[i] < cost[i] - 1e-9:
                parent[i] = k
                cost[i] = cost[k] + float(dist[i])
    if goal not in index:
        # try to attach the goal to the cheapest visible node nearby
        arr = np.asarray(nodes, dtype=float)
        dist = np.hypot(arr[:, 0] - goal[0], arr[:, 1] - goal[1])
        options = [int(i) for i in np.nonzero(dist <= radius_cells)[0] if segment_free(occ, nodes[int(i)], goal)]
        if not options:
            raise no_path(start, goal, cell_m)
        best = min(options, key=lambda i: cost[i] + dist[i])
        nodes.append(goal)
        parent.append(best)
        index[goal] = len(nodes) - 1
    path, k = [], index[goal]
    seen = set()
    while k >= 0 and k not in seen:
        seen.add(k)
        path.append(nodes[k])
        k = parent[k]
    if path[-1] != start:
        raise no_path(start, goal, cell_m)
    return chain(NAME, path[::-1], cell_m, len(nodes))
