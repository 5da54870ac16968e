"""Robot-to-robot traffic: who is around, and how a robot gets past the others or out of their way.

Robots see each other only through the ground, which relays every robot's position, velocity and
charge (``agent.vehicle.Neighbour``); ``Traffic.refresh`` keeps the fresh ones (at most 1.5 s old
in robot time), extrapolated to now, once a tick. Then, by the controller the agent runs:

- *the MADDPG actor* (default, issue 5's ``maddpg_actor.onnx``, the ``coop-local`` observation)
  drives toward the next waypoint instead of the path follower while a neighbour seen coming
  toward us is within ``NEIGHBOUR_RADIUS_M`` (``actor_wheels_in_traffic``);
- *the classical rule* (``--controller classical``, the baseline): the robot with the higher id
  pulls over to the side and waits until the lower-id one has gone by (``give_way``).

A robot with nothing to do is in the way of those at work: it gives up a pad another robot waits
for (``agent.charger_queue``) and pulls over for a robot driving toward it (``make_way``). Where it
drives to then (``parking``) is also where a robot backing off a pad goes.

A ``Traffic`` is a part of one ``AgentCore`` (``agent.core``): it reads the core's pose, clock,
vehicle and counters, and keeps the traffic state itself.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from models.coop_observation import COOP_V1, build_coop_observation
from models.fleet import AgentMode
from models.kinematics import steer_to

from agent import pads

if TYPE_CHECKING:
    from agent.core import AgentCore

Wheels = tuple[float, float]  # left, right [rad/s]

NEIGHBOUR_RADIUS_M = 0.6  # the actor drives while traffic is this near (and the memory marks neighbours this near)
NEIGHBOUR_MAX_AGE_S = 1.5  # [s, robot time] a relayed position older than this is stale
NEIGHBOUR_MAX_AHEAD_S = 1.0  # [s] ... and one this far ahead of our clock (another twin run) too
NEIGHBOUR_SILENT_S = 5.0  # [s, wall clock] a neighbour the ground has not relayed for this long is gone
MOVING_MPS = 0.01  # a neighbour faster than this is driving
YIELD_DISTANCE_M = 0.30  # the AVOID_YIELD_M parameter's default
YIELD_HOLD_EXTRA_M = 0.15  # stay pulled over while the robot we yield to is this much farther than the yield distance
YIELD_HOLD_MAX_S = 30.0  # ... but not longer than this (it may have parked for good)
AT_POINT_M = 0.015  # a pull-over or parking point this near is reached


class Traffic:
    """One robot's view of the others and its moves around them (module docstring)."""

    def __init__(self, core: AgentCore) -> None:
        self.core = core
        self.yield_m = YIELD_DISTANCE_M  # the AVOID_YIELD_M parameter (``AgentCore._apply_params``)
        self.neighbours: dict[int, tuple[float, float]] = {}  # fresh positions now (``refresh``)
        self.moving: set[int] = set()  # the neighbours driving
        self.coming: set[int] = set()  # near robots seen coming toward us since they came near (the actor's traffic)
        self.pullover: tuple[float, float] | None = None  # where we wait while giving way (classical)
        self.yield_to: int | None = None  # the robot we pulled over for
        self.yield_since_s = 0.0
        self.parking: tuple[float, float] | None = None  # where a robot with nothing to do moves out of the way

    # -- who is around ----------------------------------------------------------------------

    def refresh(self) -> None:
        """Neighbours' positions now: relayed positions at most 1.5 s old (robot time), extrapolated."""
        core = self.core
        out = {}
        self.moving = set()
        for n in core.vehicle.neighbours.values():
            age = core.now_s - n.time_boot_ms / 1000.0
            if -NEIGHBOUR_MAX_AHEAD_S <= age <= NEIGHBOUR_MAX_AGE_S and core.now_wall - n.seen_s < NEIGHBOUR_SILENT_S:
                age = max(age, 0.0)
                out[n.system_id] = (n.x_m + n.vx_mps * age, n.y_m + n.vy_mps * age)
                if math.hypot(n.vx_mps, n.vy_mps) > MOVING_MPS:
                    self.moving.add(n.system_id)
        self.neighbours = out

    def _coming_at(self, nid: int, x: float, y: float) -> bool:
        """Does neighbour ``nid`` drive toward (x, y)?"""
        n = self.core.vehicle.neighbours[nid]
        nx, ny = self.neighbours[nid]
        return n.vx_mps * (x - nx) + n.vy_mps * (y - ny) > 0

    # -- the MADDPG actor ---------------------------------------------------------------------

    def actor_wheels_in_traffic(self, x: float, y: float, waypoint: tuple[float, float]) -> Wheels | None:
        """The actor's wheel command toward ``waypoint`` while there is traffic near, else None."""
        near = {nid: xy for nid, xy in self.neighbours.items() if math.dist(xy, (x, y)) < NEIGHBOUR_RADIUS_M}
        # the actor is for traffic: a robot seen coming toward us since it came near. One standing (parked,
        # charging, not started yet) or driving away is an obstacle, which the planner goes round: the actor swung
        # wide into a shelf corner next to a robot that was starting off the other way. Traffic stays traffic
        # when it stops (two robots face to face in a corridor both stop: the actor gets them past each other,
        # the planner alone would wait forever)
        coming = {nid for nid in self.moving & set(near) if self._coming_at(nid, x, y)}
        self.coming = {nid for nid in self.coming if nid in near} | coming
        if not (near and self.coming):
            return None
        wheels = self.actor_wheels(near, waypoint)  # its trained speeds: not CRUISE_SPEED
        self.core.counters.actor_ticks += 1
        return wheels

    def actor_wheels(self, near: dict[int, tuple[float, float]], waypoint: tuple[float, float]) -> Wheels:
        """The MADDPG actor's wheel command from the coop-local observation (own row first)."""
        core = self.core
        x, y, yaw = core.pose
        s = core.vehicle.state
        ids = list(near)
        vel = [(s.vx_mps, s.vy_mps)] + [(core.vehicle.neighbours[i].vx_mps, core.vehicle.neighbours[i].vy_mps) for i in ids]
        xy = [(x, y)] + [near[i] for i in ids]
        n = len(xy)
        ir = np.full((n, 8), np.inf)
        ir[0] = core._last_ir
        obs = build_coop_observation(COOP_V1, np.array(xy), np.array([yaw] + [0.0] * (n - 1)), np.array(vel),
                                     np.array([math.hypot(s.vx_mps, s.vy_mps)] + [0.0] * (n - 1)),
                                     np.array([s.yaw_rate_radps] + [0.0] * (n - 1)), ir,
                                     np.array([waypoint] + [xy[i] for i in range(1, n)]))
        return core.actor.wheel_speeds_radps(obs[0])

    # -- the classical rule -------------------------------------------------------------------

    def give_way(self, x: float, y: float, yaw: float) -> Wheels | None:
        """Give way to a lower-id neighbour coming close: pull over to the side, wait until it has passed.

        The wheel command while giving way (toward the pull-over point, then standing), else None.
        """
        core = self.core
        neighbours = self.neighbours
        others = {nid: xy for nid, xy in neighbours.items()  # a parked or charging robot is an obstacle, not traffic
                  if nid < core.robot.id and nid in self.moving and math.dist(xy, (x, y)) < self.yield_m}
        held = self.yield_to
        if (not others and self.pullover is not None and held in neighbours
                and math.dist(neighbours[held], (x, y)) < self.yield_m + YIELD_HOLD_EXTRA_M
                and core.now_s - self.yield_since_s < YIELD_HOLD_MAX_S):
            # the robot we pulled over for may stop to replan round us: stay aside until it has gone by (it
            # used to count as parked the moment it stopped, we pulled back into its way, and both waited forever)
            others = {held: neighbours[held]}
        if not others:
            if self.pullover is not None:
                core._event("right of way given: continuing")
            self.pullover = None
            return None
        nid = min(others, key=lambda k: math.dist(others[k], (x, y)))
        if self.pullover is None:
            core.counters.yields += 1
            self.yield_to, self.yield_since_s = nid, core.now_s
            self.pullover = self.pullover_point(x, y, others[nid])
            core._event(f"yielding to robot {nid}: pulling over to ({self.pullover[0]:.2f}, {self.pullover[1]:.2f})")
        if math.dist((x, y), self.pullover) > AT_POINT_M:
            return steer_to(x, y, yaw, *self.pullover, speed_frac=0.5, slow_within_m=0.03)
        return 0.0, 0.0

    # -- out of the way -----------------------------------------------------------------------

    def make_way(self, x: float, y: float, yaw: float) -> Wheels | None:
        """A robot with nothing to do is in the way of those at work: it leaves a pad another
        robot waits for, once it holds the reserve it keeps for itself (``agent.pads``, rule 2;
        until then, and while nobody waits, it stays on the pad: charged, it neither drains nor
        drives), and off a pad it pulls over for a robot driving toward it (a finished robot must
        not sit on a drop zone or in an aisle). Wheel speeds while moving, else None."""
        core = self.core
        queue = core.queue
        pad = queue.pad_under_us() if self.parking is None else None
        if pad is not None:
            decision = queue.decision(pad)
            if decision.action == pads.PadAction.KEEP:
                return None  # on the pad, the queue rule decides; a robot coming here waits at the standoff
            queue.give_up(pad, decision)
            if core.mode != AgentMode.READY:
                return 0.0, 0.0  # queued at the standoff: the RETURNING handler drives from the next tick
            core._event(f"leaving pad {core.scenario.chargers[pad].id} free: parking at "
                        f"({self.parking[0]:.2f}, {self.parking[1]:.2f})")
        if self.parking is None:
            coming = {nid: xy for nid, xy in self.neighbours.items()
                      if nid in self.moving and math.dist(xy, (x, y)) < self.yield_m and self._coming_at(nid, x, y)}
            if coming:
                nid = min(coming, key=lambda k: math.dist(coming[k], (x, y)))
                self.parking = self.pullover_point(x, y, coming[nid])
                core.counters.yields += 1
                core._event(f"robot {nid} coming: making way to ({self.parking[0]:.2f}, {self.parking[1]:.2f})")
        return self.to_parking(x, y, yaw)

    def to_parking(self, x: float, y: float, yaw: float) -> Wheels | None:
        """Wheel speeds toward ``parking`` while it is set and not reached (then cleared), else None."""
        if self.parking is None:
            return None
        if math.dist((x, y), self.parking) > AT_POINT_M:
            return steer_to(x, y, yaw, *self.parking, speed_frac=0.5, slow_within_m=0.03)
        self.parking = None
        return None

    def pullover_point(self, x: float, y: float, other: tuple[float, float]) -> tuple[float, float]:
        """The free cell near us farthest to the side of the line toward the other robot."""
        grid = self.core.scenario.grid
        dx, dy = other[0] - x, other[1] - y
        norm = math.hypot(dx, dy) or 1.0
        ux, uy = dx / norm, dy / norm
        best, best_score = (x, y), -math.inf
        r0, c0 = grid.cell_of(x, y)
        for dr in range(-4, 5):
            for dc in range(-4, 5):
                cell = (r0 + dr, c0 + dc)
                if not grid.is_free(cell):
                    continue
                cx, cy = grid.center_of(cell)
                rx, ry = cx - x, cy - y
                if math.hypot(rx, ry) > 0.2 or math.dist((cx, cy), other) < 0.12:
                    continue
                lateral = abs(rx * uy - ry * ux)
                toward = rx * ux + ry * uy
                score = lateral - 0.6 * max(toward, 0.0) - 0.2 * max(-toward, 0.0)
                if score > best_score:
                    best, best_score = (cx, cy), score
        return best
