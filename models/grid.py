"""The occupancy grid of a scenario and its shortest-path distance fields.

Cells are indexed ``(row, col)`` = ``(iy, ix)``; cell ``(iy, ix)`` covers
``[ix*cell, (ix+1)*cell) x [iy*cell, (iy+1)*cell)`` in world metres. A cell is occupied
when its centre lies closer than the inflation radius (the robot's body radius plus a
small margin) to an obstacle or to the arena wall, so a robot whose centre stays on free
cells does not touch static geometry.

Distance fields are 8-connected geodesic distances [m] (diagonal steps cost sqrt(2)
cells and may not cut a blocked corner), ``inf`` where unreachable. The moves, their
rule and the searches live in ``models.grid_moves``; this class applies them to a
scenario's grid (``SCAN_8`` order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from models import grid_moves
from models.constants import EPUCK
from models.errors import NoPathError

if TYPE_CHECKING:
    from models.scenario import Scenario

INFLATION_MARGIN_M = 0.005  # [m] beyond the body radius


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    cell_m: float
    occupied: np.ndarray  # bool [rows, cols]
    width_m: float
    height_m: float
    _reachable: dict[tuple[int, int], np.ndarray] = field(default_factory=dict, repr=False)  # start cell -> bool mask (static map)

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape

    @classmethod
    def from_scenario(cls, scenario: "Scenario", inflate_m: float | None = None) -> "OccupancyGrid":
        inflate = EPUCK.body_radius_m + INFLATION_MARGIN_M if inflate_m is None else inflate_m
        cell = scenario.cell_m
        cols = max(1, int(math.floor(scenario.arena.width_m / cell + 1e-9)))
        rows = max(1, int(math.floor(scenario.arena.height_m / cell + 1e-9)))
        xs = (np.arange(cols) + 0.5) * cell
        ys = (np.arange(rows) + 0.5) * cell
        gx, gy = np.meshgrid(xs, ys)
        wall = np.minimum.reduce([gx, scenario.arena.width_m - gx, gy, scenario.arena.height_m - gy])
        occupied = wall < inflate
        for obstacle in scenario.obstacles:
            occupied |= obstacle.distance_to(gx, gy) < inflate
        return cls(cell, occupied, scenario.arena.width_m, scenario.arena.height_m)

    # -- coordinates -----------------------------------------------------------------

    def in_bounds_xy(self, x: float, y: float) -> bool:
        return 0.0 <= x < self.width_m and 0.0 <= y < self.height_m

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """The (row, col) containing world point (x, y) [m], clamped to the grid."""
        rows, cols = self.shape
        col = min(max(int(x / self.cell_m), 0), cols - 1)
        row = min(max(int(y / self.cell_m), 0), rows - 1)
        return (row, col)

    def center_of(self, cell: tuple[int, int]) -> tuple[float, float]:
        """World coordinates [m] of a cell's centre."""
        return ((cell[1] + 0.5) * self.cell_m, (cell[0] + 0.5) * self.cell_m)

    def is_free(self, cell: tuple[int, int]) -> bool:
        return grid_moves.is_free(self.occupied, cell)

    def is_free_xy(self, x: float, y: float) -> bool:
        return self.in_bounds_xy(x, y) and not self.occupied[self.cell_of(x, y)]

    # -- search -------------------------------------------------------------------------

    def neighbours(self, cell: tuple[int, int]) -> list[tuple[tuple[int, int], float]]:
        """Free 8-neighbours of a cell with their step cost [m]; no corner cutting (``grid_moves.moves``)."""
        return [(n, cost * self.cell_m) for n, cost in grid_moves.moves(self.occupied, cell, grid_moves.SCAN_8)]

    def distance_field(self, goal_xy: tuple[float, float], blocked: np.ndarray | None = None) -> np.ndarray:
        """Geodesic distance [m] from every cell to the goal's cell (Dijkstra, 8-connected).

        ``blocked`` optionally marks extra cells (e.g. detected people) as occupied.
        The goal's own cell is 0 even when it is occupied, so that a field to a point
        inside an obstacle reports everything else as unreachable rather than failing.
        """
        occ = self.occupied if blocked is None else (self.occupied | blocked)
        return grid_moves.distance_field(occ, self.cell_of(*goal_xy), self.cell_m, grid_moves.SCAN_8)

    def reachable(self, from_xy: tuple[float, float], to_xy: tuple[float, float]) -> bool:
        """Whether ``to_xy`` can be reached from ``from_xy`` on the static map (cached per start cell)."""
        start = self.cell_of(*from_xy)
        mask = self._reachable.get(start)
        if mask is None:
            mask = self._reachable[start] = np.isfinite(self.distance_field(from_xy))
        return bool(mask[self.cell_of(*to_xy)])

    def path(self, start_xy: tuple[float, float], goal_xy: tuple[float, float],
             field: np.ndarray | None = None) -> list[tuple[int, int]]:
        """Shortest 8-connected cell path from start to goal (both included).

        Raises ``NoPathError`` when the goal cannot be reached; never returns a partial path.
        """
        field = self.distance_field(goal_xy) if field is None else field
        cell = self.cell_of(*start_xy)
        if not math.isfinite(field[cell]):
            raise NoPathError(start_xy, goal_xy)
        cells = [cell]
        while field[cell] > 0.0:
            cell = grid_moves.descend(self.occupied, field, cell, self.cell_m, grid_moves.SCAN_8)[0]  # type: ignore[index]
            cells.append(cell)
        return cells

    def path_length_m(self, start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> float:
        """Length [m] of the shortest grid path (inf when unreachable)."""
        return float(self.distance_field(goal_xy)[self.cell_of(*start_xy)])
