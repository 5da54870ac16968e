"""The agent's default planner: the shipped general PDQN, run with onnxruntime (no torch).

``LearnedPlanner.session(grid, goal_xy)`` builds the ``egocentric-grid`` observer for one
goal (the static cost-to-go field is computed once), and ``PlanSession.decide`` gives the
next move for the robot's cell and the moving obstacles' cells; ``plan`` rolls the policy
out on the static map into a cell path. The observation is built by the very function
the training env uses (``models.observation.build_egocentric``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from models.errors import ModelsError
from models.observation import EGOCENTRIC_V1, EgocentricObserver, ObservationSpec, move_deltas
from models.onnx_policy import OnnxQPolicy, shipped_model

DEFAULT_MODEL = "pdqn_general"


class PlanningError(ModelsError):
    """The learned policy did not reach the goal (it would collide, or ran out of steps)."""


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
        """bool per move: stays on the grid, enters no ``occupied`` cell, cuts no corner."""
        h, w = occupied.shape
        r0, c0 = robot_rc
        out = np.zeros(len(self.deltas), dtype=bool)
        for k, (dr, dc) in enumerate(self.deltas):
            r, c = r0 + int(dr), c0 + int(dc)
            if not dr and not dc:
                out[k] = allow_stay
            elif 0 <= r < h and 0 <= c < w and not occupied[r, c]:
                out[k] = not (dr and dc and (occupied[r, c0] or occupied[r0, c]))
        return out


class LearnedPlanner:
    def __init__(self, model_path: str | Path | None = None, spec: ObservationSpec = EGOCENTRIC_V1) -> None:
        self.spec = spec
        self.policy = OnnxQPolicy.load(model_path or shipped_model(DEFAULT_MODEL), expected_spec=spec)

    def session(self, grid, goal_xy: tuple[float, float]) -> PlanSession:
        """A decision session toward ``goal_xy`` [m] on ``grid`` (an ``OccupancyGrid``)."""
        observer = EgocentricObserver(self.spec, grid.occupied, grid.cell_m, grid.cell_of(*goal_xy))
        return PlanSession(self.policy, observer)

    def plan(self, grid, start_xy: tuple[float, float], goal_xy: tuple[float, float],
             max_steps: int | None = None) -> list[tuple[int, int]]:
        """Roll the policy out on the static map; the cells from start to goal.

        Raises ``PlanningError`` if the policy would enter a blocked cell, cut a blocked
        corner, or has not arrived after ``max_steps`` (default 3 x the shortest path + 20).
        """
        session = self.session(grid, goal_xy)
        cost = session.observer.cost_m
        cell = grid.cell_of(*start_xy)
        goal = grid.cell_of(*goal_xy)
        if not np.isfinite(cost[cell]):
            from models.errors import NoPathError

            raise NoPathError(start_xy, goal_xy)
        limit = max_steps or int(3 * cost[cell] / grid.cell_m) + 20
        cells = [cell]
        occ = grid.occupied
        for _ in range(limit):
            if cell == goal:
                return cells
            _, nxt = session.decide(cell)
            r, c = nxt
            blocked = not (0 <= r < occ.shape[0] and 0 <= c < occ.shape[1]) or occ[r, c]
            if not blocked and r != cell[0] and c != cell[1]:
                blocked = bool(occ[r, cell[1]] or occ[cell[0], c])
            if blocked:
                raise PlanningError(f"learned policy would move from {cell} into blocked cell {nxt} (goal {goal})")
            cell = nxt
            if cells[-1] != cell:
                cells.append(cell)
        if cell == goal:
            return cells
        raise PlanningError(f"learned policy did not reach {goal} from {cells[0]} in {limit} steps")
