"""RRT-Connect (Kuffner and LaValle 2000): two trees, one from each end, that greedily
try to meet after every extension."""

from __future__ import annotations

import numpy as np

from ground.planners.base import PlanResult, check_endpoints, no_path
from ground.planners.sampling import chain, nearest, sample_free, segment_free, steer

NAME = "RRT-Connect"


def _extend(tree, target, occ, step_cells):
    nodes, parent = tree
    i = nearest(nodes, target)
    new = steer(nodes[i], target, step_cells)
    if new in nodes or not segment_free(occ, nodes[i], new):
        return None
    nodes.append(new)
    parent.append(i)
    return len(nodes) - 1


def _path(tree, k):
    nodes, parent = tree
    out = []
    while k >= 0:
        out.append(nodes[k])
        k = parent[k]
    return out


def plan(grid, start, goal, connectivity: int = 4, rng=None, step_cells: float = 3.0,
         max_iterations: int = 5000) -> PlanResult:
    occ, cell_m = grid.occupied, grid.cell_m
    check_endpoints(occ, start, goal, cell_m)
    rng = rng or np.random.default_rng(0)
    free_cells = np.argwhere(~occ)
    a, b = ([start], [-1]), ([goal], [-1])
    a_is_start = True
    for _ in range(max_iterations):
        k = _extend(a, sample_free(occ, rng, free_cells), occ, step_cells)
        if k is not None:
            target = a[0][k]
            while True:  # connect: extend b toward the new node until it gets there or is blocked
                j = nearest(b[0], target)
                if b[0][j] == target:
                    break
                if _extend(b, target, occ, step_cells) is None:
                    j = None
                    break
            if j is not None:
                pa, pb = _path(a, k), _path(b, j)
                path = pa[::-1] + pb[1:] if a_is_start else pb[::-1] + pa[1:]
                return chain(NAME, path, cell_m, len(a[0]) + len(b[0]))
        a, b = b, a
        a_is_start = not a_is_start
    raise no_path(start, goal, cell_m)
