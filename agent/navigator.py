"""Leg planning and following: PDQN on the grid, A* when it stalls, the controller to drive.

A *leg* is the way to one goal point. At the start of a leg, and whenever a detection
blocks the rest of the path (an avoidance replan) or the robot makes no progress for
``STALL_S``, the leg is planned again:

1. the learned planner (the shipped PDQN, onnxruntime) rolls its policy out on the static
   map plus the detected cells (they are given to it as its ``moving_now`` channel and
   also treated as blocked when checking its moves); the rollout fails on a loop (a cell
   visited ``LOOP_VISITS`` times), a blocked move or too many steps;
2. if it fails, A* plans that leg instead, and the fallback is counted.

The cell path becomes waypoints (cell centres with collinear runs merged, then the exact
goal point). The controller (``models.kinematics.steer_to``) turns then drives to each
waypoint within the e-puck's limits.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from models.errors import EpuckFleetError, NoPathError
from models.grid import OccupancyGrid
from models.kinematics import steer_to

from agent.astar import astar

WAYPOINT_TOLERANCE_M = 0.025
STALL_S = 4.0
REPLAN_PERIOD_S = 0.5  # at most this often around the same detections
LOOP_VISITS = 3


@dataclass
class NavStats:
    legs: int = 0
    plans: int = 0
    fallbacks: int = 0
    replans_avoid: int = 0
    replans_stall: int = 0
    unreachable: int = 0


@dataclass
class Leg:
    goal: tuple[float, float]
    tolerance_m: float
    waypoints: list[tuple[float, float]] = field(default_factory=list)
    cells: list[tuple[int, int]] = field(default_factory=list)
    planner: str = ""
    best_distance_m: float = math.inf
    progress_time_s: float = 0.0


class Navigator:
    def __init__(self, grid: OccupancyGrid, learned_planner=None) -> None:
        self.grid = grid
        self.learned = learned_planner
        self.stats = NavStats()
        self.leg: Leg | None = None
        self._last_replan_s = -math.inf
        self.planning_s = 0.0  # wall seconds spent planning (for the tick-time split)
        self.on_event = lambda text: None

    # -- planning ----------------------------------------------------------------------

    def _rollout(self, start: tuple[int, int], goal_xy: tuple[float, float], blocked: np.ndarray) -> list[tuple[int, int]]:
        if self.learned is None:
            raise EpuckFleetError("no learned planner loaded")
        session = self.learned.session(self.grid, goal_xy)
        goal = self.grid.cell_of(*goal_xy)
        cost = session.observer.cost_m
        if not np.isfinite(cost[start]):
            raise NoPathError(self.grid.center_of(start), goal_xy)
        limit = int(3 * cost[start] / self.grid.cell_m) + 20
        occ = self.grid.occupied | blocked
        cells, visits, cell = [start], {start: 1}, start
        for _ in range(limit):
            if cell == goal:
                return cells
            _, nxt = session.decide(cell, blocked)
            r, c = nxt
            if not (0 <= r < occ.shape[0] and 0 <= c < occ.shape[1]) or occ[r, c] or (
                    r != cell[0] and c != cell[1] and (occ[r, cell[1]] or occ[cell[0], c])):
                raise EpuckFleetError(f"learned policy moved into a blocked cell {nxt}")
            if nxt != cell:
                visits[nxt] = visits.get(nxt, 0) + 1
                if visits[nxt] >= LOOP_VISITS:
                    raise EpuckFleetError(f"learned policy loops at {nxt}")
                cells.append(nxt)
            cell = nxt
        if cell == goal:
            return cells
        raise EpuckFleetError("learned policy ran out of steps")

    def _plan_cells(self, start_xy, goal_xy, blocked: np.ndarray) -> tuple[list[tuple[int, int]], str]:
        start = self.grid.cell_of(*start_xy)
        blocked = blocked.copy()
        blocked[start] = False
        goal_cell = self.grid.cell_of(*goal_xy)
        blocked[goal_cell] = False  # a person standing on the goal is waited for, not planned around forever
        self.stats.plans += 1
        if self.learned is not None:
            try:
                return self._rollout(start, goal_xy, blocked), "pdqn"
            except EpuckFleetError as error:
                self.stats.fallbacks += 1
                self.on_event(f"planner fallback to A*: {error}")
        try:
            return astar(self.grid.occupied | blocked, start, goal_cell), "astar"
        except NoPathError:
            # the detections close the way: plan on the static map and let avoidance wait
            return astar(self.grid.occupied, start, goal_cell), "astar-static"

    def _waypoints(self, cells: list[tuple[int, int]], goal_xy) -> list[tuple[float, float]]:
        points: list[tuple[float, float]] = []
        for i in range(1, len(cells) - 1):
            a, b, c = cells[i - 1], cells[i], cells[i + 1]
            if (b[0] - a[0], b[1] - a[1]) != (c[0] - b[0], c[1] - b[1]):
                points.append(self.grid.center_of(b))
        points.append(goal_xy)
        return points

    def start_leg(self, start_xy, goal_xy, blocked: np.ndarray, now_s: float, tolerance_m: float = WAYPOINT_TOLERANCE_M) -> None:
        self.stats.legs += 1
        self.leg = Leg(goal_xy, tolerance_m, progress_time_s=now_s)
        self._replan(start_xy, blocked)

    def _replan(self, start_xy, blocked: np.ndarray) -> None:
        started = time.perf_counter()
        try:
            self._replan_inner(start_xy, blocked)
        finally:
            self.planning_s += time.perf_counter() - started

    def _replan_inner(self, start_xy, blocked: np.ndarray) -> None:
        leg = self.leg
        assert leg is not None
        try:
            cells, planner = self._plan_cells(start_xy, leg.goal, blocked)
        except NoPathError:
            self.stats.unreachable += 1
            cells, planner = [], "none"
        leg.cells, leg.planner = cells, planner
        leg.waypoints = self._waypoints(cells, leg.goal) if cells else [leg.goal]

    # -- following ---------------------------------------------------------------------

    def path_blocked(self, blocked: np.ndarray, x_m: float, y_m: float) -> bool:
        """Whether a detection sits on the remaining path (the next few cells)."""
        leg = self.leg
        if leg is None or not leg.cells:
            return False
        here = self.grid.cell_of(x_m, y_m)
        try:
            index = leg.cells.index(here)
        except ValueError:
            index = 0
        ahead = leg.cells[index + 1:index + 10]
        return any(blocked[c] for c in ahead if c != self.grid.cell_of(*leg.goal))

    def follow(self, x_m: float, y_m: float, yaw_rad: float, now_s: float, blocked: np.ndarray) -> tuple[float, float, bool]:
        """(left, right wheel speeds [rad/s], arrived) for this tick."""
        leg = self.leg
        if leg is None:
            return 0.0, 0.0, True
        distance = math.dist((x_m, y_m), leg.goal)
        if distance <= leg.tolerance_m:
            self.leg = None
            return 0.0, 0.0, True
        if distance < leg.best_distance_m - 0.01:
            leg.best_distance_m = distance
            leg.progress_time_s = now_s
        elif now_s - leg.progress_time_s > STALL_S:
            self.stats.replans_stall += 1
            leg.progress_time_s = now_s
            leg.best_distance_m = distance
            self.on_event(f"no progress for {STALL_S:g} s: replanning")
            self._replan((x_m, y_m), blocked)
        elif now_s - self._last_replan_s >= REPLAN_PERIOD_S and self.path_blocked(blocked, x_m, y_m):
            self._last_replan_s = now_s
            self.stats.replans_avoid += 1
            self.on_event("obstacle on the route: replanning around it")
            self._replan((x_m, y_m), blocked)
        if leg.planner == "astar-static" and self.path_blocked(blocked, x_m, y_m):
            return 0.0, 0.0, False  # no way round the detection: wait for it to pass
        while len(leg.waypoints) > 1 and math.dist((x_m, y_m), leg.waypoints[0]) <= WAYPOINT_TOLERANCE_M:
            leg.waypoints.pop(0)  # corners are reached, not cut: the map is inflated by only 5 mm past the body
        tx, ty = leg.waypoints[0]
        final = len(leg.waypoints) == 1
        left, right = steer_to(x_m, y_m, yaw_rad, tx, ty, slow_within_m=0.05 if final else 0.02,
                               turn_in_place_rad=0.35)
        return left, right, False

    @property
    def fallback_rate(self) -> float:
        return self.stats.fallbacks / self.stats.plans if self.stats.plans else 0.0
