"""What every planner returns, and the grid helpers they share.

Cells are ``(row, col)`` of an occupancy grid (``models.grid.OccupancyGrid`` or anything
with ``occupied`` [rows, cols] and ``cell_m``). Moves are 4- or 8-connected; a diagonal
move may not cut a blocked corner (the same rule as the distance fields and the envs).

``expanded`` is the paper's "search space": the number of cells a graph search took
off its frontier (DFS: cells visited), or the number of tree nodes a sampling planner
grew. ``moves`` is the paper's "path length" in cells traversed (start excluded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.errors import NoPathError

Cell = tuple[int, int]
MOVES_4 = [(1, 0), (0, 1), (-1, 0), (0, -1)]  # N, E, S, W (row grows north)
MOVES_8 = MOVES_4 + [(1, 1), (-1, 1), (-1, -1), (1, -1)]


@dataclass(frozen=True)
class PlanResult:
    planner: str
    cells: list[Cell]  # start .. goal, each step a 4/8-neighbour move
    length_m: float  # Euclidean length of the path [m]
    expanded: int  # search space (see the module docstring)

    @property
    def moves(self) -> int:
        return len(self.cells) - 1


def free(occ: np.ndarray, cell: Cell) -> bool:
    r, c = cell
    return 0 <= r < occ.shape[0] and 0 <= c < occ.shape[1] and not occ[r, c]


def neighbours(occ: np.ndarray, cell: Cell, connectivity: int) -> list[tuple[Cell, float]]:
    """Free neighbours with their step cost in cells (1 or sqrt 2), no corner cutting."""
    out = []
    r, c = cell
    for dr, dc in MOVES_8 if connectivity == 8 else MOVES_4:
        n = (r + dr, c + dc)
        if not free(occ, n):
            continue
        if dr and dc and not (free(occ, (r + dr, c)) and free(occ, (r, c + dc))):
            continue
        out.append((n, math.sqrt(2.0) if dr and dc else 1.0))
    return out


def check_endpoints(occ: np.ndarray, start: Cell, goal: Cell, cell_m: float) -> None:
    for cell in (start, goal):
        if not free(occ, cell):
            raise NoPathError(_xy(start, cell_m), _xy(goal, cell_m))


def _xy(cell: Cell, cell_m: float) -> tuple[float, float]:
    return ((cell[1] + 0.5) * cell_m, (cell[0] + 0.5) * cell_m)


def no_path(start: Cell, goal: Cell, cell_m: float) -> NoPathError:
    return NoPathError(_xy(start, cell_m), _xy(goal, cell_m))


def path_length_cells(cells: list[Cell]) -> float:
    return float(sum(math.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(cells, cells[1:])))


def backtrack(parent: dict[Cell, Cell | None], goal: Cell) -> list[Cell]:
    cells = [goal]
    while parent[cells[-1]] is not None:
        cells.append(parent[cells[-1]])  # type: ignore[arg-type]
    return cells[::-1]


def result(name: str, cells: list[Cell], cell_m: float, expanded: int) -> PlanResult:
    return PlanResult(name, cells, path_length_cells(cells) * cell_m, expanded)


def octile(a: Cell, b: Cell) -> float:
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dr, dc) + (math.sqrt(2.0) - 1.0) * min(dr, dc)


def manhattan(a: Cell, b: Cell) -> float:
    return float(abs(a[0] - b[0]) + abs(a[1] - b[1]))
