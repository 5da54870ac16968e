"""Grid geometry in one place: the moves, the move rule, A*, distance fields, cost-to-go.

Cells are ``(row, col)`` of a bool occupancy array (``True`` = blocked); the row grows
north and the column east (``models.grid``). Every planner, environment and observation
builder of the project moves on the grid by the rule written here:

**The move rule.** A move ``(d_row, d_col)`` (each -1, 0 or 1) from cell ``v`` is allowed
when ``v + d`` lies on the grid and is free and, for a diagonal move, both orthogonal
neighbours ``v + (d_row, 0)`` and ``v + (0, d_col)`` are free: a diagonal never cuts a
blocked corner. Off-grid cells count as blocked. The cell moved *from* is not checked
(a robot pushed into an inflated margin may still move out). A straight move costs 1
cell, a diagonal ``sqrt(2)`` cells (``step_cost_cells``).

The rule comes in three shapes for three kinds of caller, all tested to agree
(``tests/models/test_grid_geometry.py``): ``move_allowed`` / ``moves`` for one cell
(searches), ``moves_allowed`` for a batch of cells (the vectorised envs, the scheduler's
first-step headings) and ``allowed_mask`` for every cell of a grid at once (the distance
fields).

**Move orders.** Callers enumerate the 8 (or 4) moves in different orders, and the order
decides ties (which of two equally short paths a search returns, which action index a
move is), so every order in use is named here and each caller keeps the one it had:

* ``COMPASS_8`` N, NE, E, SE, S, SW, W, NW: the learned planners' action space (plus
  ``STAY``) and the grid env's movers' headings; ``COMPASS_4`` N, E, S, W.
* ``PAPER2_4`` N, S, W, E: the federated-DQN paper's "up, down, left, right" actions.
* ``AXES_THEN_DIAGONALS_8`` N, E, S, W, NE, SE, SW, NW: the classical planners
  (``ground.planners``), whose 4-connected set is ``COMPASS_4``.
* ``SCAN_8`` S, N, W, E, SW, SE, NW, NE: ``distance_field``, the paths descended on it,
  ``astar`` and the scheduler's headings.
* ``RASTER_8`` row-major over the 3 x 3 block (SW, S, SE, W, E, NW, N, NE):
  ``cost_to_go_m``.

**Shortest paths.** ``distance_field`` (Dijkstra on one grid, a heap) and
``cost_to_go_m`` (Bellman-Ford relaxation over a batch of grids, vectorised numpy) give
the same geodesic distance [m]; both are kept because each is the fast one for its
callers. ``astar`` is the agent's A* between two cells.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Iterable, Sequence
from typing import cast

import numpy as np

from models.errors import NoPathError

Cell = tuple[int, int]
Move = tuple[int, int]  # (d_row, d_col)

SQRT2 = math.sqrt(2.0)

N: Move = (1, 0)
NE: Move = (1, 1)
E: Move = (0, 1)
SE: Move = (-1, 1)
S: Move = (-1, 0)
SW: Move = (-1, -1)
W: Move = (0, -1)
NW: Move = (1, -1)
STAY: Move = (0, 0)

COMPASS_8: tuple[Move, ...] = (N, NE, E, SE, S, SW, W, NW)
COMPASS_4: tuple[Move, ...] = (N, E, S, W)
PAPER2_4: tuple[Move, ...] = (N, S, W, E)
AXES_THEN_DIAGONALS_8: tuple[Move, ...] = COMPASS_4 + (NE, SE, SW, NW)
SCAN_8: tuple[Move, ...] = (S, N, W, E, SW, SE, NW, NE)
RASTER_8: tuple[Move, ...] = tuple((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc)


def step_cost_cells(move: Move) -> float:
    """Length of a move in cells: 1 straight, ``sqrt(2)`` diagonal (0 for ``STAY``)."""
    dr, dc = move
    if dr and dc:
        return SQRT2
    return 1.0 if dr or dc else 0.0


# ----------------------------------------------------------------------------- the rule


def is_free(occupied: np.ndarray, cell: Cell) -> bool:
    """Whether ``cell`` lies on the grid and is not blocked."""
    r, c = cell
    return 0 <= r < occupied.shape[0] and 0 <= c < occupied.shape[1] and not occupied[r, c]


def move_allowed(occupied: np.ndarray, cell: Cell, move: Move) -> bool:
    """The move rule (module docstring) for one move from one cell.

    ``STAY`` is allowed exactly when ``cell`` itself is free (it "enters" its own cell).
    """
    r, c = cell
    dr, dc = move
    if not is_free(occupied, (r + dr, c + dc)):
        return False
    return not (dr and dc) or (is_free(occupied, (r + dr, c)) and is_free(occupied, (r, c + dc)))


def moves(occupied: np.ndarray, cell: Cell, order: Sequence[Move] = SCAN_8) -> list[tuple[Cell, float]]:
    """The allowed moves from ``cell`` as ``(neighbour, step cost in cells)``, in ``order``."""
    r, c = cell
    return [((r + dr, c + dc), step_cost_cells((dr, dc))) for dr, dc in order if move_allowed(occupied, cell, (dr, dc))]


def moves_allowed(occupied: np.ndarray, cells: np.ndarray, move: np.ndarray | Move) -> np.ndarray:
    """The move rule for a batch: bool ``[K]``, whether ``cells[k] + move[k]`` is allowed.

    ``occupied`` is one grid ``[H, W]`` shared by all ``K`` cells, or one grid per cell
    ``[K, H, W]``; ``cells`` is int ``[K, 2]``; ``move`` one move ``[2]`` or one per cell
    ``[K, 2]``.
    """
    occ = np.asarray(occupied, dtype=bool)
    rc = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    d = np.broadcast_to(np.asarray(move, dtype=np.int64), rc.shape)
    h, w = occ.shape[-2:]
    if occ.ndim == 3:
        idx = np.arange(len(rc))

        def blocked(r: np.ndarray, c: np.ndarray) -> np.ndarray:
            return cast(np.ndarray, occ[idx, r, c])
    else:
        def blocked(r: np.ndarray, c: np.ndarray) -> np.ndarray:
            return cast(np.ndarray, occ[r, c])
    tr, tc = rc[:, 0] + d[:, 0], rc[:, 1] + d[:, 1]
    inside = (tr >= 0) & (tr < h) & (tc >= 0) & (tc < w)
    ok = inside & ~blocked(np.clip(tr, 0, h - 1), np.clip(tc, 0, w - 1))
    diagonal = (d[:, 0] != 0) & (d[:, 1] != 0)
    corner_a = blocked(np.clip(tr, 0, h - 1), rc[:, 1])
    corner_b = blocked(rc[:, 0], np.clip(tc, 0, w - 1))
    return cast(np.ndarray, ok & ~(diagonal & (corner_a | corner_b)))


def allowed_mask(occupied: np.ndarray, move: Move) -> np.ndarray:
    """The move rule for every cell at once: bool ``[..., H, W]``, whether ``move`` from that cell is allowed.

    ``occupied`` is ``[H, W]`` or a batch ``[N, H, W]``.
    """
    occ = np.asarray(occupied, dtype=bool)
    h, w = occ.shape[-2:]
    freep = np.zeros(occ.shape[:-2] + (h + 2, w + 2), dtype=bool)  # off-grid is blocked
    freep[..., 1:-1, 1:-1] = ~occ
    dr, dc = move
    ok = freep[..., 1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
    if dr and dc:
        ok = ok & freep[..., 1 + dr:1 + dr + h, 1:1 + w] & freep[..., 1:1 + h, 1 + dc:1 + dc + w]
    return ok.copy()


# ----------------------------------------------------------------------------- heuristics


def octile_cells(a: Cell, b: Cell) -> float:
    """Octile distance [cells] as ``max + (sqrt 2 - 1) min`` (the classical planners' form)."""
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dr, dc) + (SQRT2 - 1.0) * min(dr, dc)


def octile_sum_cells(a: Cell, b: Cell) -> float:
    """Octile distance [cells] as ``(dr + dc) + (sqrt 2 - 2) min`` (the agent's A*'s form).

    The same distance as ``octile_cells``, rounded differently in floating point; kept
    apart so that each A* breaks its ties exactly as it always has.
    """
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    return (dr + dc) + (SQRT2 - 2.0) * min(dr, dc)


def manhattan_cells(a: Cell, b: Cell) -> float:
    return float(abs(a[0] - b[0]) + abs(a[1] - b[1]))


# ----------------------------------------------------------------------------- A*


def astar(occupied: np.ndarray, start: Cell, goal: Cell, *, order: Sequence[Move] = SCAN_8,
          heuristic: Callable[[Cell, Cell], float] = octile_sum_cells) -> list[Cell]:
    """A* (Hart, Nilsson and Raphael 1968): the cells from ``start`` to ``goal``, both included.

    Moves by the move rule in ``order``; the frontier is ordered by (f, g, cell), so ties
    go to the deeper node, then to the smaller cell. ``start`` is not checked (a robot in
    an inflated margin plans out of it); a blocked ``goal`` or no way to it raises
    ``NoPathError(start, goal)`` (cells), never a partial path.
    """
    if not is_free(occupied, goal):
        raise NoPathError(start, goal)
    steps = [(move, step_cost_cells(move)) for move in order]
    g = {start: 0.0}
    parent: dict[Cell, Cell] = {}
    heap = [(heuristic(start, goal), 0.0, start)]
    closed: set[Cell] = set()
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
        for move, step in steps:
            if not move_allowed(occupied, cell, move):
                continue
            n = (r + move[0], c + move[1])
            new = cost + step
            if new < g.get(n, math.inf):
                g[n] = new
                parent[n] = cell
                heapq.heappush(heap, (new + heuristic(n, goal), new, n))
    raise NoPathError(start, goal)


# ----------------------------------------------------------------------------- distance fields


def distance_field(occupied: np.ndarray, goal: Cell, cell_m: float, order: Sequence[Move] = SCAN_8) -> np.ndarray:
    """Geodesic distance [m] from every cell to ``goal`` (Dijkstra), ``inf`` where unreachable.

    The goal's own cell is 0 even when it is blocked, and then everything else is
    unreachable. Relaxes the moves in ``order``; the heap breaks ties by cell index.
    """
    occ = np.asarray(occupied, dtype=bool)
    rows, cols = occ.shape
    dist = np.full(rows * cols, np.inf)
    start = goal[0] * cols + goal[1]
    dist[start] = 0.0
    if occ[goal]:
        return dist.reshape(rows, cols)
    relax = [(move[0] * cols + move[1], step_cost_cells(move) * cell_m, allowed_mask(occ, move).ravel().tolist())
             for move in order]
    heap = [(0.0, start)]
    while heap:
        d, idx = heapq.heappop(heap)
        if d > dist[idx]:
            continue
        for offset, cost, allowed in relax:
            if not allowed[idx]:
                continue
            n = idx + offset
            nd = d + cost
            if nd < dist[n]:
                dist[n] = nd
                heapq.heappush(heap, (nd, n))
    return dist.reshape(rows, cols)


def descend(occupied: np.ndarray, field: np.ndarray, cell: Cell, cell_m: float,
            order: Sequence[Move] = SCAN_8) -> tuple[Cell, float] | None:
    """The steepest allowed step down ``field`` [m] from ``cell``: ``(neighbour, step [m])``.

    Minimises ``field[neighbour] + step``; the first move in ``order`` wins a tie. ``None``
    when no move is allowed.
    """
    options = [(n, cost * cell_m) for n, cost in moves(occupied, cell, order)]
    if not options:
        return None
    return min(options, key=lambda nc: field[nc[0]] + nc[1])


def cost_to_go_m(occupied: np.ndarray, goal_rc: np.ndarray, cell_m: float | np.ndarray, moves: int = 8) -> np.ndarray:
    """Geodesic distance [m] to the goal cell on a batch of grids (8- or 4-connected).

    ``occupied`` is bool ``[N, H, W]`` (or ``[H, W]``), ``goal_rc`` int ``[N, 2]`` (or
    ``[2]``). The move rule of this module (diagonals sqrt(2) cells, no corner cutting;
    ``moves=4``: straight moves only); the goal cell is 0, unreachable cells are ``inf``,
    and a goal on a blocked cell leaves everything else unreachable. Computed by
    vectorised Bellman-Ford relaxation over the whole batch (numpy, no Python loop over
    cells), so a pool of training maps gets its fields in one call. Relaxes in
    ``RASTER_8`` order.
    """
    single = occupied.ndim == 2
    occ = np.asarray(occupied, dtype=bool)[None] if single else np.asarray(occupied, dtype=bool)
    goals = np.asarray(goal_rc, dtype=np.int64).reshape(-1, 2)
    n, h, w = occ.shape
    cell = np.broadcast_to(np.asarray(cell_m, dtype=np.float64), (n,)).reshape(n, 1, 1)
    free = ~occ
    dist = np.full((n, h + 2, w + 2), np.inf)
    idx = np.arange(n)
    goal_free = free[idx, goals[:, 0], goals[:, 1]]
    dist[idx, goals[:, 0] + 1, goals[:, 1] + 1] = 0.0
    # For each move (dr, dc) from a cell v to its neighbour u = v + (dr, dc), where it is
    # allowed: v takes u's distance plus the step.
    allowed = []
    for dr, dc in RASTER_8:
        if moves == 4 and dr and dc:
            continue
        ok = free & allowed_mask(occ, (dr, dc)) & goal_free[:, None, None]
        allowed.append((dr, dc, step_cost_cells((dr, dc)), ok))
    inner = dist[:, 1:-1, 1:-1]
    for _ in range(h * w):
        before = inner.copy()
        for dr, dc, cost, ok in allowed:
            cand = dist[:, 1 + dr:1 + dr + h, 1 + dc:1 + dc + w] + cost * cell
            np.minimum(inner, np.where(ok, cand, np.inf), out=inner)
        if np.array_equal(before, inner):
            break
    out = inner.copy()
    return out[0] if single else out


def deltas(order: Iterable[Move], stay: bool = False) -> np.ndarray:
    """A move order as an int array ``[K, 2]`` (with ``STAY`` appended when ``stay``)."""
    return np.array(list(order) + ([STAY] if stay else []), dtype=np.int64)
