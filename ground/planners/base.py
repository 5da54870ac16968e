"""What every planner returns, and the grid helpers they share.

Cells are ``(row, col)`` of an occupancy grid (``models.grid.OccupancyGrid`` or anything
with ``occupied`` [rows, cols] and ``cell_m``). Moves are 4- or 8-connected; a diagonal
move may not cut a blocked corner: the move rule of ``models.grid_moves``, the same as the
distance fields' and the envs'. The planners enumerate moves in N, E, S, W[, NE, SE, SW,
NW] order (``COMPASS_4`` and ``AXES_THEN_DIAGONALS_8``), which decides their ties.

``expanded`` is the paper's "search space": the number of cells a graph search took
off its frontier (DFS: cells visited), or the number of tree nodes a sampling planner
grew. ``moves`` is the paper's "path length" in cells traversed (start excluded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models import grid_moves
from models.errors import NoPathError
from models.grid_moves import manhattan_cells as manhattan  # noqa: F401  (the planners' heuristics, re-exported)
from models.grid_moves import octile_cells as octile  # noqa: F401

Cell = tuple[int, int]


@dataclass(frozen=True)
class PlanResult:
    planner: str
    cells: list[Cell]  # start .. goal, each step a 4/8-neighbour move
    length_m: float  # Euclidean length of the path [m]
    expanded: int  # search space (see the module docstring)

    @property
    def moves(self) -> int:
        return len(self.cells) - 1


free = grid_moves.is_free


def neighbours(occ: np.ndarray, cell: Cell, connectivity: int) -> list[tuple[Cell, float]]:
    """Free neighbours with their step cost in cells (1 or sqrt 2), no corner cutting."""
    return grid_moves.moves(occ, cell, grid_moves.AXES_THEN_DIAGONALS_8 if connectivity == 8 else grid_moves.COMPASS_4)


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
