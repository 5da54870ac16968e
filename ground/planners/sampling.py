"""Shared pieces of the sampling planners (RRT, RRT-Connect, RRT*) on a grid.

Tree nodes are free cell centres. A segment between two nodes is usable when every cell
of its *supercover* (each cell the straight segment touches, stepping one axis at a time)
is free, so the segment can be driven as a 4-connected chain of free cells; that chain is
the path the robot follows and what ``moves`` counts. ``length_m`` is the Euclidean length
of the tree's segments, what the robot would drive between waypoints.
"""

from __future__ import annotations

import math

import numpy as np

from ground.planners.base import Cell, PlanResult, free


def supercover(a: Cell, b: Cell) -> list[Cell]:
    (r, c), (r1, c1) = a, b
    nr, nc = abs(r1 - r), abs(c1 - c)
    sr, sc = (1 if r1 > r else -1), (1 if c1 > c else -1)
    cells = [(r, c)]
    ir = ic = 0
    while ir < nr or ic < nc:
        tr = (0.5 + ir) / nr if nr else math.inf
        tc = (0.5 + ic) / nc if nc else math.inf
        if tr <= tc:
            r += sr
            ir += 1
        else:
            c += sc
            ic += 1
        cells.append((r, c))
    return cells


def segment_free(occ: np.ndarray, a: Cell, b: Cell) -> bool:
    """Both directions: ties in the supercover walk break differently each way, and a
    rewired RRT* edge is driven in the other direction than it was checked."""
    return all(free(occ, cell) for cell in supercover(a, b)) and all(free(occ, cell) for cell in supercover(b, a))


def steer(a: Cell, b: Cell, step_cells: float) -> Cell:
    d = math.hypot(b[0] - a[0], b[1] - a[1])
    if d <= step_cells:
        return b
    t = step_cells / d
    return (int(round(a[0] + t * (b[0] - a[0]))), int(round(a[1] + t * (b[1] - a[1]))))


def sample_free(occ: np.ndarray, rng: np.random.Generator, free_cells: np.ndarray) -> Cell:
    r, c = free_cells[rng.integers(len(free_cells))]
    return (int(r), int(c))


def nearest(nodes: list[Cell], target: Cell) -> int:
    arr = np.asarray(nodes)
    return int(np.argmin((arr[:, 0] - target[0]) ** 2 + (arr[:, 1] - target[1]) ** 2))


def chain(name: str, waypoints: list[Cell], cell_m: float, expanded: int) -> PlanResult:
    cells = [waypoints[0]]
    length = 0.0
    for a, b in zip(waypoints, waypoints[1:]):
        cells += supercover(a, b)[1:]
        length += math.hypot(b[0] - a[0], b[1] - a[1])
    return PlanResult(name, cells, length * cell_m, expanded)
