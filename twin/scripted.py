"""A built-in scripted driver: follows grid shortest paths through a fixed task list.

It is not the agent (no learned planner, no avoidance, no battery management); it is the
twin's own test pilot, used by ``python -m twin run`` and the benchmarks, in-process or
over the bridge. It sees only its pose, as a real robot's driver would.

Each robot gets the scenario's tasks round-robin in file order, does them nearest-first,
then drives to its home charger and parks there. Per leg: the distance field to the
leg's goal (cached), a carrot ``LOOKAHEAD_CELLS`` ahead along the shortest path, and a
turn-then-drive controller within the e-puck's wheel limits. A leg that takes longer than
``LEG_TIMEOUT_S`` (blocked by a person or another robot) is abandoned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.constants import EPUCK
from models import grid_moves
from models.frames import wrap_angle
from models.kinematics import wheel_speeds
from models.scenario import Scenario, Task

LOOKAHEAD_CELLS = 3
GOAL_TOLERANCE_M = 0.02
LEG_TIMEOUT_S = 120.0
TURN_IN_PLACE_RAD = 0.6
CRUISE_FRACTION = 0.85


@dataclass
class Leg:
    goal: tuple[float, float]
    action: str  # "grab", "release", "dwell", "park"
    dwell_s: float = 0.0
    label: str = ""


@dataclass(frozen=True)
class DriverOutput:
    left_radps: float
    right_radps: float
    gripper: bool | None = None  # True grab, False release, None nothing
    done: bool = False


def assign_round_robin(scenario: Scenario) -> dict[int, list[Task]]:
    ids = [r.id for r in scenario.robots]
    out: dict[int, list[Task]] = {rid: [] for rid in ids}
    for i, task in enumerate(scenario.tasks):
        out[ids[i % len(ids)]].append(task)
    return out


class ScriptedDriver:
    def __init__(self, scenario: Scenario, robot_id: int, tasks: list[Task]) -> None:
        self.scenario = scenario
        self.grid = scenario.grid
        self.robot = scenario.robot(robot_id)
        self.legs = self._plan(tasks)
        self.leg_index = 0
        self._fields: dict[tuple[float, float], np.ndarray] = {}
        self._leg_started_s: float | None = None
        self._dwell_started_s: float | None = None
        self.abandoned: list[str] = []

    def _plan(self, tasks: list[Task]) -> list[Leg]:
        legs: list[Leg] = []
        position = self.robot.start.xy
        remaining = list(tasks)
        while remaining:
            task = min(remaining, key=lambda t: math.dist(position, (t.x_m, t.y_m)))
            remaining.remove(task)
            if task.kind == "collect":
                zone = self.scenario.drop_zone(task.drop_zone)  # type: ignore[arg-type]
                legs.append(Leg((task.x_m, task.y_m), "grab", label=task.id))
                legs.append(Leg((zone.x_m, zone.y_m), "release", label=task.id))
                position = (zone.x_m, zone.y_m)
            else:
                legs.append(Leg((task.x_m, task.y_m), "dwell", task.service_s + 0.5, label=task.id))
                position = (task.x_m, task.y_m)
        home = self.scenario.charger(self.robot.home_charger)
        legs.append(Leg(home.pose.xy, "park", label=f"charger {home.id}"))
        return legs

    @property
    def done(self) -> bool:
        return self.leg_index >= len(self.legs)

    def _field(self, goal: tuple[float, float]) -> np.ndarray:
        if goal not in self._fields:
            self._fields[goal] = self.grid.distance_field(goal)
        return self._fields[goal]

    def _carrot(self, x: float, y: float, goal: tuple[float, float]) -> tuple[float, float]:
        field = self._field(goal)
        cell = self.grid.cell_of(x, y)
        if not math.isfinite(field[cell]):
            return goal  # off the free grid (pushed): head straight for the goal
        for _ in range(LOOKAHEAD_CELLS):
            if field[cell] <= 0:
                return goal
            step = grid_moves.descend(self.grid.occupied, field, cell, self.grid.cell_m, grid_moves.SCAN_8)
            if step is None:
                break
            cell = step[0]
        if field[cell] <= 0:
            return goal
        return self.grid.center_of(cell)

    def command(self, x_m: float, y_m: float, yaw_rad: float, time_s: float) -> DriverOutput:
        """Wheel speeds (and maybe a gripper action) for the current pose."""
        if self.done:
            return DriverOutput(0.0, 0.0, done=True)
        leg = self.legs[self.leg_index]
        if self._leg_started_s is None:
            self._leg_started_s = time_s
        if time_s - self._leg_started_s > LEG_TIMEOUT_S:
            self.abandoned.append(leg.label)
            return self._next_leg()
        if math.dist((x_m, y_m), leg.goal) <= GOAL_TOLERANCE_M or self._dwell_started_s is not None:
            if leg.action == "dwell":
                if self._dwell_started_s is None:
                    self._dwell_started_s = time_s
                if time_s - self._dwell_started_s < leg.dwell_s:
                    return DriverOutput(0.0, 0.0)
                return self._next_leg()
            if leg.action == "park":
                self.leg_index += 1
                return DriverOutput(0.0, 0.0, done=True)
            self._next_leg()
            return DriverOutput(0.0, 0.0, gripper=leg.action == "grab")
        tx, ty = self._carrot(x_m, y_m, leg.goal)
        error = wrap_angle(math.atan2(ty - y_m, tx - x_m) - yaw_rad)
        distance = math.dist((x_m, y_m), leg.goal)
        if abs(error) > TURN_IN_PLACE_RAD:
            v, w = 0.0, math.copysign(min(3.0 * abs(error), EPUCK.max_yaw_rate_radps), error)
        else:
            v = CRUISE_FRACTION * EPUCK.max_speed_mps * math.cos(error) * min(1.0, distance / 0.05 + 0.2)
            w = 3.0 * error
        left, right = wheel_speeds(v, w)
        return DriverOutput(left, right)

    def _next_leg(self) -> DriverOutput:
        self.leg_index += 1
        self._leg_started_s = None
        self._dwell_started_s = None
        return DriverOutput(0.0, 0.0, done=self.done)
