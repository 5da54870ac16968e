"""The agent's default planner: the shipped general PDQN, run with onnxruntime (no torch).

``LearnedPlanner.session(grid, goal_xy)`` builds the ``egocentric-grid`` observer for one
goal (the static cost-to-go field is computed once), and ``PlanSession.decide`` gives the
next move for the robot's cell and the moving obstacles' cells; ``plan`` rolls the policy
out on the static map into a cell path. The observation is built by the very function
the training env uses (``models.observation.build_egocentric``).

``rollout`` is the one PDQN rollout: ``plan`` calls it on the static map, the agent's
navigator (``agent.navigator``) with its detections, its shield and its loop check.
Each way a rollout fails is its own ``PlanningError`` subclass carrying the cells
involved, so each caller words (or re-raises) the failure its own way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from models import grid_moves
from models.errors import ModelsError, NoPathError
from models.observation import (
    EGOCENTRIC_V1,
    EgocentricObserver,
    ObservationSpec,
    move_deltas,
)
from models.onnx_policy import OnnxQPolicy, shipped_model

if TYPE_CHECKING:
    from models.grid import OccupancyGrid


class RolloutTally(Protocol):
    """What ``rollout`` counts into (``tally=``): the moves made and how many the shield replaced."""

    moves: int
    shielded: int

DEFAULT_MODEL = "pdqn_general"


Cell = tuple[int, int]


class PlanningError(ModelsError):
    """The learned policy did not reach the goal (it would collide, or ran out of steps)."""


class RolloutBlockedError(PlanningError):
    """The policy chose a move into a blocked cell, off the grid or across a blocked corner."""

    def __init__(self, cell: Cell, next_cell: Cell, goal: Cell) -> None:
        self.cell, self.next_cell, self.goal = cell, next_cell, goal
        super().__init__(f"learned policy would move from {cell} into blocked cell {next_cell} (goal {goal})")


class RolloutLoopError(PlanningError):
    """The rollout entered the same cell ``loop_visits`` times."""

    def __init__(self, cell: Cell) -> None:
        self.cell = cell
        super().__init__(f"learned policy loops at {cell}")


class RolloutBoxedInError(PlanningError):
    """The shielded rollout had no allowed move at its start cell."""

    def __init__(self, cell: Cell) -> None:
        self.cell = cell
        super().__init__(f"learned policy is boxed in at {cell}")


class RolloutStepsError(PlanningError):
    """The rollout had not arrived after its step budget."""

    def __init__(self, start: Cell, goal: Cell, max_steps: int) -> None:
        self.start, self.goal, self.max_steps = start, goal, max_steps
        super().__init__(f"learned policy did not reach {goal} from {start} in {max_steps} steps")


@dataclass
class PlanSession:
    policy: OnnxQPolicy
    observer: EgocentricObserver
    previous_move: int = field(default=-1)
    overridden: bool = field(default=False)

    def __post_init__(self) -> None:
        self.deltas = move_deltas(self.observer.spec)
        self.stay = len(self.deltas) - 1
        if self.previous_move < 0:
            self.previous_move = self.stay

    def decide(self, robot_rc: tuple[int, int], moving_now: np.ndarray | None = None,
               moving_prev: np.ndarray | None = None, allowed: np.ndarray | None = None) -> tuple[int, tuple[int, int]]:
        """(move index, the cell it leads to) for the robot at ``robot_rc``.

        With ``allowed`` (bool per move), the move is the best-valued allowed one: a
        shield over the greedy policy. ``overridden`` says whether it changed the
        policy's own first choice.
        """
        obs = self.observer.observe(robot_rc, moving_now, moving_prev, self.previous_move)
        q = self.policy.q_values(obs)
        move = int(np.argmax(q))
        self.overridden = False
        if allowed is not None and not allowed[move]:
            if not allowed.any():
                raise PlanningError(f"no allowed move from {robot_rc}")
            move = int(np.argmax(np.where(allowed, q, -np.inf)))
            self.overridden = True
        self.previous_move = move
        d = self.deltas[move]
        return move, (int(robot_rc[0] + d[0]), int(robot_rc[1] + d[1]))

    def free_moves(self, robot_rc: tuple[int, int], occupied: np.ndarray, allow_stay: bool = True) -> np.ndarray:
        """bool per move: stays on the grid, enters no ``occupied`` cell, cuts no corner
        (``grid_moves.move_allowed``); "stay" is ``allow_stay``."""
        out = np.zeros(len(self.deltas), dtype=bool)
        for k, (dr, dc) in enumerate(self.deltas):
            out[k] = grid_moves.move_allowed(occupied, robot_rc, (int(dr), int(dc))) if dr or dc else allow_stay
        return out


def rollout(session: PlanSession, start: Cell, max_steps: int, *, occupied: np.ndarray,
            moving_now: np.ndarray | None = None, shield: bool = False, loop_visits: int | None = None,
            tally: RolloutTally | None = None) -> list[Cell]:
    """Roll the policy of ``session`` out from ``start`` to its goal; the cells, both included.

    Every move is checked against ``occupied`` by the move rule (``grid_moves``); a move
    the rule refuses raises ``RolloutBlockedError``. ``moving_now`` is given to the policy
    as its moving-obstacle channel (a frozen snapshot). ``max_steps`` bounds the decisions;
    not arriving raises ``RolloutStepsError``. A "stay" adds no cell.

    ``shield``: each move is the best-valued one that the move rule allows, that is not
    "stay" and that enters no cell this rollout has already visited; at a dead end the
    rollout steps back one cell (``RolloutBoxedInError`` when boxed in at ``start``).
    ``loop_visits``: entering a cell that many times raises ``RolloutLoopError`` (``None``:
    no loop check). ``tally``: an object with int attributes ``moves`` and ``shielded``
    (e.g. the navigator's ``NavStats``), counted as the rollout goes, also when it fails:
    each decision is a move, each shield override and each step back a shielded one.
    """
    goal = session.observer.goal_rc
    cells, visits, cell = [start], {start: 1}, start
    for _ in range(max_steps):
        if cell == goal:
            return cells
        allowed = None
        if shield:
            allowed = session.free_moves(cell, occupied, allow_stay=False)
            for k, (dr, dc) in enumerate(session.deltas):
                allowed[k] &= (cell[0] + int(dr), cell[1] + int(dc)) not in visits
            if not allowed.any():  # a dead end: step back along the path and take the next best move there
                if len(cells) == 1:
                    raise RolloutBoxedInError(cell)
                cells.pop()
                cell = cells[-1]
                if tally is not None:
                    tally.shielded += 1
                    tally.moves += 1
                continue
        _, nxt = session.decide(cell, moving_now, allowed=allowed)
        if tally is not None:
            tally.moves += 1
            tally.shielded += session.overridden
        if not grid_moves.move_allowed(occupied, cell, (nxt[0] - cell[0], nxt[1] - cell[1])):
            raise RolloutBlockedError(cell, nxt, goal)
        if nxt != cell:
            visits[nxt] = visits.get(nxt, 0) + 1
            if loop_visits is not None and visits[nxt] >= loop_visits:
                raise RolloutLoopError(nxt)
            cells.append(nxt)
        cell = nxt
    if cell == goal:
        return cells
    raise RolloutStepsError(start, goal, max_steps)


class LearnedPlanner:
    def __init__(self, model_path: str | Path | None = None, spec: ObservationSpec = EGOCENTRIC_V1) -> None:
        self.spec = spec
        self.policy = OnnxQPolicy.load(model_path or shipped_model(DEFAULT_MODEL), expected_spec=spec)

    def session(self, grid: OccupancyGrid, goal_xy: tuple[float, float]) -> PlanSession:
        """A decision session toward ``goal_xy`` [m] on ``grid`` (an ``OccupancyGrid``)."""
        observer = EgocentricObserver(self.spec, grid.occupied, grid.cell_m, grid.cell_of(*goal_xy))
        return PlanSession(self.policy, observer)

    def plan(self, grid: OccupancyGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float],
             max_steps: int | None = None) -> list[tuple[int, int]]:
        """Roll the policy out on the static map; the cells from start to goal.

        Raises ``PlanningError`` if the policy would enter a blocked cell, cut a blocked
        corner, or has not arrived after ``max_steps`` (default 3 x the shortest path + 20).
        """
        session = self.session(grid, goal_xy)
        cost = session.observer.cost_m
        cell = grid.cell_of(*start_xy)
        if not np.isfinite(cost[cell]):
            raise NoPathError(start_xy, goal_xy)
        limit = max_steps or int(3 * cost[cell] / grid.cell_m) + 20
        try:
            return rollout(session, cell, limit, occupied=grid.occupied)
        except PlanningError as error:  # raised as plain PlanningError, as it always was; the typed one is its cause
            raise PlanningError(str(error)) from error
