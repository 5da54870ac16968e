"""Kinematic motion of people (moving obstacles), independent of pybullet.

A ``loop`` person walks its waypoints in order at constant speed and wraps round. A
``random_walk`` person draws targets from its own seeded generator inside its region,
keeping only targets whose straight segment from the current position stays clear of
static obstacles by the person's radius, and walks to each in turn.
"""

from __future__ import annotations

import math

import numpy as np

from models.scenario import Person, Scenario, segment_blocker

BOXED_IN_PAUSE_S = 1.0  # a person with no clear way anywhere waits this long before looking again


class PersonMotion:
    def __init__(self, person: Person, scenario: Scenario, seed: int) -> None:
        self.person = person
        self._obstacles = scenario.obstacles
        self.x_m, self.y_m = person.start
        self.heading_rad = 0.0
        self._rng = np.random.default_rng([seed, person.path.seed])
        self._pause_s = 0.0
        if person.path.kind == "loop":
            self._targets = list(person.path.waypoints[1:]) + [person.path.waypoints[0]]
            self._index = 0
        else:
            self._target = self._draw_target() or (self.x_m, self.y_m)

    def _clear(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        """Whether the straight walk to (x1, y1) keeps the person's radius off the obstacles
        (``models.scenario.segment_blocker``, in the variant this class always used)."""
        return segment_blocker(self._obstacles, (x0, y0), (x1, y1), self.person.radius_m, end_sample=False,
                               interpolation="linspace", touching_blocks=True) is None

    def _draw_target(self) -> tuple[float, float] | None:
        xmin, ymin, xmax, ymax = self.person.path.region
        for _ in range(50):
            x, y = float(self._rng.uniform(xmin, xmax)), float(self._rng.uniform(ymin, ymax))
            if self._clear(self.x_m, self.y_m, x, y):
                return (x, y)
        return None  # boxed in: stand still a while, then draw again

    def _current_target(self) -> tuple[float, float]:
        return self._targets[self._index] if self.person.path.kind == "loop" else self._target

    def advance(self, dt_s: float) -> None:
        """Walk ``dt_s`` seconds along the path."""
        if self._pause_s > 0:
            self._pause_s -= dt_s
            return
        remaining = self.person.speed_mps * dt_s
        for _ in range(16):  # at most a few waypoints per tick
            tx, ty = self._current_target()
            gap = math.dist((self.x_m, self.y_m), (tx, ty))
            if gap > remaining:
                self.heading_rad = math.atan2(ty - self.y_m, tx - self.x_m)
                self.x_m += remaining * math.cos(self.heading_rad)
                self.y_m += remaining * math.sin(self.heading_rad)
                return
            self.x_m, self.y_m = tx, ty
            remaining -= gap
            if self.person.path.kind == "loop":
                self._index = (self._index + 1) % len(self._targets)
            else:
                target = self._draw_target()
                if target is None:
                    self._pause_s = BOXED_IN_PAUSE_S
                    return
                self._target = target
            if remaining <= 0:
                return

    @property
    def velocity_mps(self) -> tuple[float, float]:
        return (self.person.speed_mps * math.cos(self.heading_rad), self.person.speed_mps * math.sin(self.heading_rad))
