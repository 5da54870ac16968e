"""Getting out of the way of something that comes at a robot standing still.

People (in the twin as in a warehouse) do not stop for a small robot. A robot that waits
for a person to pass, holds a service point or sits in an emergency stop gets walked into
unless it moves. So, while the robot does not drive (it may turn on the spot), the gap to
the nearest IR hit that the static map does not explain is watched: a gap that shrinks by
more than ``CLOSING_M`` (the mean of the last ``WINDOW_S`` against the mean of the window
``LAG_S`` before it, where seeing nothing counts as the IR's full 7 cm), means
something is coming at it (the robot itself did not move toward it). Known neighbour
robots are left to the robot-robot rules.

The robot then goes to an escape point ``ESCAPE_M`` away: of 16 directions, those whose
straight way is free on the static map and of fresh detections, the one scoring best on
distance from the threat plus its offset to the side of the threat's line of approach
(stepping aside lets a walker pass; running ahead of it only postpones the contact), less
``TURN_COST_M_PER_RAD`` for each radian it must turn first. A point behind is reached in
reverse with no turn (the e-puck turns on the spot at about
5 rad/s, so a side point costs some 0.3 s of turning); at most ``EVADE_S``, or until an IR
on the side it drives toward reads closer than the stop distance. Then it stands
``SETTLE_S`` (still watching, and escaping again if need be) to let the walker go by; the
state machine carries on (a hold point it was pushed off is driven back
to, a leg is replanned from where it stands).

People in ``python -m ground bench agent`` walk at 3-8 cm/s; the IR sees 7 cm, which
leaves about a second.
"""

from __future__ import annotations

import math
from collections import deque

from models.constants import EPUCK
from models.kinematics import steer_to

from agent.perception import REAR_SENSORS

WINDOW_S = 0.2
LAG_S = 0.3
CLOSING_M = 0.006  # 4 noise sigmas of a one-window mean (the twin's IR noise is 1.5 mm)
WARN_M = 0.05
STILL_MPS = 0.01
EVADE_S = 2.5
ESCAPE_M = 0.14
REVERSE_WHEEL_RADPS = 5.0
TURN_COST_M_PER_RAD = 0.04  # turning first is time the walker keeps coming: worth about 4 cm of escape per radian
STOP_M = 0.012
SETTLE_S = 3.0  # after an escape, stand this long (still watching) so the walker passes before we go on


class Evasion:
    def __init__(self, grid) -> None:
        self._grid = grid  # the static map (an ``OccupancyGrid``)
        self._history: deque[tuple[float, float, float]] = deque()  # (time, gap, world bearing of the hit)
        self._until_s = -math.inf
        self._settle_until_s = -math.inf
        self._target: tuple[float, float] | None = None
        self.count = 0
        self.last_bearing_deg = 0.0

    @property
    def target(self) -> tuple[float, float] | None:
        """The escape point being driven to, or None."""
        return self._target

    def _closing(self, now_s: float) -> float | None:
        """The world bearing of what is coming at us, or None."""
        recent = [(d, b) for t, d, b in self._history if t >= now_s - WINDOW_S]
        old = [min(d, EPUCK.ir_range_m) for t, d, _ in self._history if now_s - LAG_S - WINDOW_S <= t < now_s - LAG_S]
        if len(recent) < 2 or len(old) < 2 or not all(d < WARN_M for d, _ in recent):
            return None
        mean_now = sum(d for d, _ in recent) / len(recent)
        if sum(old) / len(old) - mean_now > CLOSING_M:  # nothing seen counts as the IR's full range
            return recent[-1][1]
        return None

    def _way_free(self, x: float, y: float, tx: float, ty: float, blocked) -> bool:
        grid = self._grid
        for k in range(1, 8):
            px, py = x + (tx - x) * k / 7, y + (ty - y) * k / 7
            if not grid.is_free_xy(px, py):
                return False
            if k > 2 and blocked[grid.cell_of(px, py)]:
                return False
        return True

    def _escape_point(self, x: float, y: float, yaw: float, bearing: float, blocked) -> tuple[float, float] | None:
        threat = (x + 0.08 * math.cos(bearing), y + 0.08 * math.sin(bearing))
        best, best_score = None, -math.inf
        for k in range(16):
            a = k * math.pi / 8
            tx, ty = x + ESCAPE_M * math.cos(a), y + ESCAPE_M * math.sin(a)
            if not self._way_free(x, y, tx, ty, blocked):
                continue
            side = abs(math.sin(a - bearing)) * ESCAPE_M
            relative = math.atan2(math.sin(a - yaw), math.cos(a - yaw))
            turn = 0.0 if math.cos(relative) < -0.7 else abs(relative)  # reversing needs no turn
            score = math.dist((tx, ty), threat) + 0.5 * side - TURN_COST_M_PER_RAD * turn
            if score > best_score:
                best, best_score = (tx, ty), score
        return best

    def _blocked_toward(self, ir, reverse: bool) -> bool:
        sensors = REAR_SENSORS if reverse else (0, 7)  # reversing, or the two sensors straight ahead
        return any(math.isfinite(ir[i]) and ir[i] < STOP_M for i in sensors)

    def _drive(self, x: float, y: float, yaw: float, ir) -> tuple[float, float] | None:
        tx, ty = self._target  # type: ignore[misc]
        if math.dist((x, y), (tx, ty)) < 0.015:
            return None
        relative = math.atan2(ty - y, tx - x) - yaw
        if math.cos(relative) < -0.7:  # behind: straight back, no turn
            return None if self._blocked_toward(ir, True) else (-REVERSE_WHEEL_RADPS, -REVERSE_WHEEL_RADPS)
        left, right = steer_to(x, y, yaw, tx, ty, speed_frac=1.0, slow_within_m=0.03, turn_in_place_rad=0.35)
        if left + right > 0 and self._blocked_toward(ir, False):
            return None
        return left, right

    def step(self, now_s: float, x: float, y: float, yaw: float, hits, ir, speed_mps: float, blocked,
             allowed: bool) -> tuple[float, float] | None:
        """Wheel speeds while evading (or starting to), else None (the caller's command stands).

        ``hits``: this tick's IR hit points in the world that the static map does not
        explain (and that are not a known neighbour robot); ``blocked``: a function giving the
        detections' cells (bool ``[rows, cols]``), called only when an escape is planned.
        """
        if not allowed:
            self._history.clear()
            self._target = None
            return None
        if self._target is not None:
            wheels = self._drive(x, y, yaw, ir) if now_s < self._until_s else None
            if wheels is not None:
                return wheels
            self._target = None
            self._history.clear()
            self._settle_until_s = now_s + SETTLE_S
            return 0.0, 0.0
        if abs(speed_mps) > STILL_MPS:
            self._history.clear()  # driving: gaps change by our own motion (turning on the spot does not)
            return None
        if hits:
            hx, hy = min(hits, key=lambda h: math.dist(h, (x, y)))
            gap = math.dist((hx, hy), (x, y)) - EPUCK.body_radius_m
            self._history.append((now_s, gap, math.atan2(hy - y, hx - x)))
        else:
            self._history.append((now_s, math.inf, 0.0))
        while self._history and self._history[0][0] < now_s - LAG_S - WINDOW_S - 0.05:
            self._history.popleft()
        bearing = self._closing(now_s)
        if bearing is None:
            return (0.0, 0.0) if now_s < self._settle_until_s else None
        self.last_bearing_deg = math.degrees(math.atan2(math.sin(bearing - yaw), math.cos(bearing - yaw)))
        self._target = self._escape_point(x, y, yaw, bearing, blocked())
        wheels = self._drive(x, y, yaw, ir) if self._target is not None else None
        if wheels is None:
            self._target = None
            return (0.0, 0.0) if now_s < self._settle_until_s else None
        self.count += 1
        self._until_s = now_s + EVADE_S
        return wheels
