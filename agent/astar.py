"""A* on the occupancy grid (8-connected, no corner cutting, octile heuristic).

The agent's fallback planner: used for a leg when the learned policy stalls or loops.
Hart, Nilsson and Raphael (1968). Raises ``NoPathError`` rather than returning a partial
path when the goal cannot be reached.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from models.errors import NoPathError

SQRT2 = math.sqrt(2.0)
_MOVES = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),
          (-1, -1, SQRT2), (-1, 1, SQRT2), (1, -1, SQRT2), (1, 1, SQRT2)]


def astar(blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]]:
    """Cells from ``start`` to ``goal`` (both included) avoiding ``blocked`` [rows, cols]."""
    rows, cols = blocked.shape

    def free(r: int, c: int) -> bool:
        return 0 <= r < rows and 0 <= c < cols and not blocked[r, c]

    def h(r: int, c: int) -> float:
        dr, dc = abs(r - goal[0]), abs(c - goal[1])
        return (dr + dc) + (SQRT2 - 2.0) * min(dr, dc)

    if not free(*goal):
        raise NoPathError(start, goal)
    g = {start: 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    heap = [(h(*start), 0.0, start)]
    closed: set[tuple[int, int]] = set()
    while heap:
        _, cost, cell = heapq.heappop(heap)
        if cell in closed:
            continue
        if cell == goal:
            path = [cell]
            while cell in parent:
                cell = parent[cell]
                path.append(cell)
            return path[::-1]
        closed.add(cell)
        r, c = cell
        for dr, dc, step in _MOVES:
            nr, nc = r + dr, c + dc
            if not free(nr, nc) or (dr and dc and not (free(r + dr, c) and free(r, c + dc))):
                continue
            new = cost + step
            if new < g.get((nr, nc), math.inf):
                g[(nr, nc)] = new
                parent[(nr, nc)] = cell
                heapq.heappush(heap, (new + h(nr, nc), new, (nr, nc)))
    raise NoPathError(start, goal)
