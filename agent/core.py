"""The agent's brain: the mission state machine, run once per bridge tick.

| state (``AgentMode``) | does | leaves for |
| --- | --- | --- |
| BOOT | loads the scenario and models, opens the links | IDLE |
| IDLE (disarmed) | wheels stopped | READY (armed) |
| READY (armed) | holds, waiting for ``MISSION_START`` | NAVIGATING (start), RETURNING (RTL) |
| NAVIGATING to item k | plans and follows the leg to item k's point; checks the battery every tick | SERVICING (arrived), RETURNING (battery low), FAILSAFE_HOLD |
| SERVICING item k | holds the service time, or runs the gripper and waits for its ACK | NAVIGATING (item k+1), READY (mission done), DOCKING (top-up next to a free charger) |
| RETURNING to charge | leg to the charger (the mission's next assigned one, else home); waits at a standoff while the pad is taken | DOCKING |
| DOCKING | fine approach onto the pad | CHARGING |
| CHARGING | stopped on the pad until the charge reaches the target | RESUMING (a mission was interrupted), NAVIGATING (the item was a charge stop), READY |
| RESUMING | leg back to the interrupted item | NAVIGATING |
| PAUSED | mode HOLD (or DO_PAUSE_CONTINUE): wheels stopped, the mission kept; charges if it must | NAVIGATING (mode AUTO resumes at the current item), RETURNING |
| FAILSAFE_HOLD | link lost (action hold) or commanded: wheels stopped | the state before, when the link is back |
| DEPLETED | battery flat: nothing moves | (never) |

Every transition goes out as ``STATUSTEXT``, as the heartbeat's Rover mode and the
``AGENT_MODE`` named value (``VehicleEndpoint.set_mode``, ``models.fleet``) and into the MCAP
log; texts number items as a GCS shows them (the mission's first item is item 1, item 0
being home on the wire). The parameters a GCS sets (``agent.params``: cruise speed, battery reserve and charge
target, stop and yield distances) take effect on the next tick. ``MISSION_ITEM_REACHED`` is sent
when an item is *done* (after its service time or its gripper ACK) and ``MISSION_CURRENT``
then names the next one.

Avoidance (the first paper's fig. 8): sense (IR every tick, the ViT on camera frames at the
camera rate, neighbours from the ground),
decide whether a detection is on the route, plan an avoidance move (replan around the
detected cells; if no way round exists, wait for the obstacle to pass), execute, resume.
An emergency stop holds the wheels while a front IR reads closer than the stop distance.
A robot standing still (waiting, holding, stopped) that sees something coming at it on
its IR drives out of its way (``agent.evasion``): people do not stop for robots.
Between robots: by default the shipped MADDPG actor (issue 5's ``maddpg_actor.onnx``,
onnxruntime, the ``coop-local`` observation) drives toward the next waypoint while a
neighbour relayed by the ground is within 0.6 m; with ``--controller classical`` the
robot with the higher id pulls over and waits instead (the baseline).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from models.constants import EPUCK
from models.coop_observation import COOP_V1, build_coop_observation
from models.fleet import AgentMode
from models.kinematics import steer_to
from models.mavlink_io import mavlink
from models.mission_items import MAV_CMD_DOCK_AND_CHARGE, MissionItem
from models.scenario import Scenario

from agent import pads
from agent.battery import BatteryConfig, BatteryManager
from agent.evasion import Evasion
from agent.navigator import Navigator
from agent.perception import ObstacleMemory
from agent.vehicle import VehicleEndpoint

DOCK_TOLERANCE_M = 0.012
STANDOFF_M = 0.16
YIELD_DISTANCE_M = 0.30  # the AVOID_YIELD_M parameter's default
NEIGHBOUR_RADIUS_M = 0.6
GRIPPER_WAIT_S = 1.0
GRIPPER_TRIES = 2  # resend a gripper command that got no answer this many times
REGRABS = 2  # after a failed grab, close in on the pick point and try again this many times
REGRAB_TOLERANCE_M = 0.012
CHARGE_WAIT_S = 2.0
BACKOFF_AFTER_S = 1.0  # an emergency stop longer than this backs the robot off
BACKOFF_S = 0.5
SERVICE_DRIFT_M = 0.04  # pushed farther than this off a hold point: drive back to it
HOLD_STILL_MPS = 0.015  # moving faster than this during a hold starts the hold again
SERVICE_MARGIN_S = 0.25  # hold a little past the service time, so the hold is complete whatever the tick phase
# Who gives a pad up to whom, and when: ``agent.pads`` (its thresholds live there).
PARK_MIN_M, PARK_MAX_M = STANDOFF_M + 0.10, STANDOFF_M + 0.30  # where a robot done with a pad parks
STANDOFF_RING_M = STANDOFF_M + 0.06  # a stopped robot this near a pad (and not on it) waits for it
STANDOFF_TOO_CLOSE_M = STANDOFF_M - 0.05  # a robot waiting nearer than this boxes the holder in: it backs off
PARK_SPARE_FRAC = 0.10  # a finished robot giving a pad up parks away from it only this far above its queue reserve
IDLE_SETTLE_S = 2.0  # armed and idle this long before it goes to charge on its own (a start usually follows the arm)
GO_ON_SPARE_FRAC = 0.10
GO_ON_BARE_SPARE_FRAC = 0.05  # what is left of that spare when a robot about to run flat waits: less, and the first
# battery check after leaving sends it straight back (the margin it learns moves by a few % from one leg to the next)
DOCK_GIVE_UP_S = 12.0  # a fine approach that has not reached the pad by then backs out and tries again
# Stepping out of someone's way is a reflex, not a mission action: it works disarmed (idle, a restarted agent
# waiting for the ground), holding (failsafe) and waiting, as well as at work. Not on a pad (the queue's business),
# and not flat or without a bridge.
EVADE_MODES = (AgentMode.IDLE, AgentMode.READY, AgentMode.NAVIGATING, AgentMode.SERVICING, AgentMode.RETURNING,
               AgentMode.RESUMING, AgentMode.FAILSAFE_HOLD, AgentMode.PAUSED)
CLOCK_JUMP_BACK_S = 0.5  # the bridge's time went back this much: a restarted twin
YIELD_HOLD_EXTRA_M = 0.15  # stay pulled over while the robot we yield to is this much farther than YIELD_DISTANCE_M
YIELD_HOLD_MAX_S = 30.0  # ... but not longer than this (it may have parked for good)
DRIVING_MIN_M = 1e-3  # [m] moved in one tick to count as driving when learning the battery margin
CAMERA_DISTRUST_REPLANS = 8  # avoidance replans on one leg before its camera-only detections are left out
HOLD_OFF_S = 15.0  # a pad given up to another robot is left to it this long (or until it is on it)


@dataclass
class AgentCounters:
    ticks: int = 0
    emergency_stops: int = 0
    detections: int = 0
    camera_detections: int = 0
    actor_ticks: int = 0
    yields: int = 0
    charges: int = 0
    topups: int = 0
    battery_returns: int = 0
    pad_releases: int = 0
    evasions: int = 0


class AgentCore:
    def __init__(self, scenario: Scenario, robot_id: int, vehicle: VehicleEndpoint, learned_planner=None,
                 battery: BatteryConfig | None = None, log=None, detector=None, actor=None) -> None:
        self.scenario = scenario
        self.robot = scenario.robot(robot_id)
        self.vehicle = vehicle
        self.log = log
        self.detector = detector
        self.actor = actor  # the MADDPG actor: drives instead of the controller while neighbours are near
        self.nav = Navigator(scenario.grid, learned_planner)
        self.nav.on_event = self._nav_event
        self.evasion = Evasion(scenario.grid)
        self._leg_goal: tuple[float, float] | None = None
        self._camera_distrusted = False
        self._leg_replans_base = 0
        self.memory = ObstacleMemory(scenario.grid, scenario.obstacles, (scenario.arena.width_m, scenario.arena.height_m),
                                     clutter_xy=tuple((c.x_m, c.y_m) for c in scenario.clutter),
                                     drop_zones=scenario.drop_zones)
        self.battery = BatteryManager(scenario.grid, self.robot.battery_wh * 3600.0, battery)
        self.counters = AgentCounters()
        self.now_s = 0.0
        self.pose = (self.robot.start.x_m, self.robot.start.y_m, self.robot.start.yaw_rad)
        self._phase_started_s = 0.0
        self._charger: int | None = None  # index of the charger being used
        self._yield_m = YIELD_DISTANCE_M
        self._apply_params()
        self._charge_target = self.battery.config.target_frac
        self._resume_item: int | None = None
        self._after_charge: str = "ready"  # "resume", "next", "ready", "hold"
        self._gripper_sent: bool = False
        self._gripper_result: int | None = None
        self._gripper_tries = 0  # resends after no answer
        self.carrying = False  # the gripper holds an item (persisted; reconciled with the robot's gripper ACK)
        self._gripper_holding: bool | None = None  # what the last gripper ACK said the gripper holds
        self._regrabs = 0  # re-approaches after a failed grab
        self._regrab_xy: tuple[float, float] | None = None
        self._pullover: tuple[float, float] | None = None
        self._yield_to: int | None = None  # the robot we pulled over for
        self._standoff_goal: tuple[int, tuple[float, float]] | None = None  # (charger, where to queue at it)
        self._traffic: set[int] = set()  # near robots seen coming toward us since they came near
        self._mode_before_lost = AgentMode.IDLE  # the state a lost bridge interrupted
        self._yield_since_s = 0.0
        self._parking: tuple[float, float] | None = None  # where a robot with nothing to do moves out of the way
        self._hold_off_pad: tuple[int, float] | None = None  # (charger, until): a pad we gave up, left to another
        self._turn_wait: tuple[int, float] | None = None  # (charger, since): a free pad left to a needier robot
        self._neighbours: dict[int, tuple[float, float]] = {}
        self._moving_neighbours: set[int] = set()
        self._last_ir = (math.inf,) * 8
        self._logged_mode = vehicle.state.mode
        self._backoff_until_s = -math.inf
        self.mode_redock = False
        self._plan_logged_s = -math.inf
        self._emergency_since_s = 0.0
        self.timing = {"perception": 0.0, "planning": 0.0, "control": 0.0, "logging": 0.0}  # wall s per stage
        self._yield_command = (0.0, 0.0)
        self._last_replan_s = -math.inf
        self._was_emergency = False
        self._last_xy = self.pose[:2]
        self._last_energy_j = math.nan
        self.vehicle.mission.on_new_mission = self._new_mission

    # -- helpers --------------------------------------------------------------------------

    def _event(self, text: str, level: int = 2) -> None:
        if self.log is not None:
            self.log.log(level, text)

    def _nav_event(self, text: str) -> None:
        self._event(text)
        if text.startswith("planner fallback"):
            self.vehicle.statustext(mavlink.MAV_SEVERITY_INFO, text[:150])

    def _say(self, severity: int, text: str) -> None:
        self.vehicle.statustext(severity, text)
        self._event(text, 3 if severity <= mavlink.MAV_SEVERITY_WARNING else 2)

    def _set_mode(self, mode: AgentMode, why: str = "") -> None:
        if mode != self.vehicle.state.mode:
            self._event(f"state {self.vehicle.state.mode.label} -> {mode.label}{': ' + why if why else ''}")
        self.vehicle.set_mode(mode, why)
        self._logged_mode = mode
        self._phase_started_s = self.now_s

    @property
    def mode(self) -> AgentMode:
        return self.vehicle.state.mode

    def _new_mission(self) -> None:
        if self.mode in (AgentMode.NAVIGATING, AgentMode.SERVICING, AgentMode.RESUMING):
            self.nav.leg = None
            self._set_mode(AgentMode.READY if self.vehicle.state.armed else AgentMode.IDLE, "new mission loaded")

    def _items(self) -> list[MissionItem]:
        return self.vehicle.mission.items

    def _charger_xy(self, index: int) -> tuple[float, float]:
        return self.scenario.chargers[index].pose.xy

    def _home_index(self) -> int:
        return [c.id for c in self.scenario.chargers].index(self.robot.home_charger)

    def _charger_for_return(self) -> int:
        """The mission's next assigned charger, else the home charger."""
        for item in self._items()[self.vehicle.mission.current:]:
            if item.command == MAV_CMD_DOCK_AND_CHARGE:
                return int(item.param1)
        return self._home_index()

    def _fresh_neighbours(self) -> dict[int, tuple[float, float]]:
        """Neighbours' positions now: relayed positions at most 1.5 s old (robot time), extrapolated."""
        out = {}
        self._moving_neighbours = set()
        for n in self.vehicle.neighbours.values():
            age = self.now_s - n.time_boot_ms / 1000.0
            if -1.0 <= age <= 1.5 and self.now_wall - n.seen_s < 5.0:
                age = max(age, 0.0)
                out[n.system_id] = (n.x_m + n.vx_mps * age, n.y_m + n.vy_mps * age)
                if math.hypot(n.vx_mps, n.vy_mps) > 0.01:
                    self._moving_neighbours.add(n.system_id)
        return out

    def _free_reachable_charger(self, taken_index: int) -> int | None:
        """Another charger reachable with the reserve left: a free one, nearest first, else one whose
        holder will make way for us soon (``pads.will_make_way``: a finished robot sitting on it
        charged, say), nearest first."""
        here = self.pose[:2]
        options = []
        for index, charger in enumerate(self.scenario.chargers):
            if index == taken_index:
                continue
            if self._pad_taken(index):
                if not pads.will_make_way(self._shown_frac(), self._pad_holder_frac(index)):
                    continue
                rank = 1
            else:
                rank = 0
            needed = self.battery.needed_j(here, [], 0.0, charger.pose.xy)
            if not self.battery.must_charge(needed):
                options.append((rank, self.battery.distance_m(here, charger.pose.xy), index))
        return min(options)[2] if options else None

    def _pad_taken(self, index: int) -> bool:
        charger = self.scenario.chargers[index]
        return any(math.dist(xy, charger.pose.xy) <= charger.pad_radius_m + 0.02 for xy in self._neighbours.values())

    def _near_pad(self, index: int, moving_too: bool = False) -> list[pads.Waiter]:
        """Neighbours at this pad's standoff, not on it, with their relayed charge (NaN: not heard):
        the stopped ones (those waiting for it), or with ``moving_too`` also those driving there."""
        charger = self.scenario.chargers[index]
        return [pads.Waiter(nid, self.vehicle.neighbours[nid].battery_frac) for nid, xy in self._neighbours.items()
                if charger.pad_radius_m + 0.02 < math.dist(xy, charger.pose.xy) <= STANDOFF_RING_M
                and (moving_too or nid not in self._moving_neighbours)]

    def _waiting_for_pad(self, index: int) -> list[pads.Waiter]:
        """The stopped neighbours waiting at this pad's standoff."""
        return self._near_pad(index)

    def _pad_holder_frac(self, index: int) -> float:
        """The relayed charge of the neighbour on this pad (NaN: none, or not heard)."""
        charger = self.scenario.chargers[index]
        for nid, xy in self._neighbours.items():
            if math.dist(xy, charger.pose.xy) <= charger.pad_radius_m + 0.02:
                return self.vehicle.neighbours[nid].battery_frac
        return math.nan

    def _shown_frac(self) -> float:
        """Our charge as the others see it (the relayed 1 % field), so that queue order agrees."""
        shown = self.vehicle.state.remaining_frac
        return shown if math.isfinite(shown) else self.battery.soc_frac

    def _pad_energy(self, index: int) -> pads.PadEnergy:
        config = self.battery.config
        return pads.PadEnergy(self.battery.capacity_j, self.battery.idle_w, self.scenario.chargers[index].power_w,
                              config.reserve_frac, config.target_frac)

    def _finished(self) -> bool:
        """No mission work left to protect: idle after the mission, or charging to be ready or to hold."""
        return self.mode == AgentMode.READY or self._after_charge in ("ready", "hold")

    def _idle_needs_charge(self, index: int, spare_frac: float = 0.0) -> bool:
        """A robot with nothing to do goes to charge while it can still reach charger ``index`` and
        outwait one whole charge of a robot ahead of it there (``agent.pads``, rule 2), with
        ``spare_frac`` of capacity to spare."""
        trip_j = self.battery.needed_j(self.pose[:2], [], 0.0, self._charger_xy(index))
        spare_j = spare_frac * self.battery.capacity_j
        return self.battery.must_charge(trip_j + self._pad_energy(index).queue_reserve_j() + spare_j)

    def _pad_decision(self, index: int) -> pads.PadDecision:
        """Keep the pad we are on, leave it, or swap it for a robot about to run flat (``agent.pads``)."""
        waiting = self._waiting_for_pad(index)
        if not waiting:
            return pads.PadDecision(pads.PadAction.KEEP)
        finished = self._finished()
        target = self.battery.config.target_frac if self.mode == AgentMode.READY else self._charge_target
        battery = self.battery
        holder = pads.Holder(self.robot.id, battery.soc_frac, target, finished,
                             go_on_frac=0.0 if finished else self._go_on_frac(GO_ON_SPARE_FRAC),
                             go_on_bare_frac=0.0 if finished else self._go_on_frac(GO_ON_BARE_SPARE_FRAC),
                             trip_j=2 * PARK_MAX_M * battery.energy_per_m_j * battery.margin)  # out and back
        return pads.holder_decision(holder, waiting, self._pad_energy(index))

    def _give_up_pad(self, index: int, decision: pads.PadDecision) -> None:
        """Act on a decision to leave or swap the pad we are on (and count it as a hand-over)."""
        self.counters.pad_releases += 1
        waiter = decision.waiter
        self._say(mavlink.MAV_SEVERITY_INFO, f"giving pad {self.scenario.chargers[index].id} to robot "
                  f"{waiter.robot_id if waiter else '?'} (at {waiter.frac if waiter else math.nan:.0%}; we hold "
                  f"{self.battery.soc_frac:.0%}): {decision.why}")
        finished = self._finished()
        if decision.action == pads.PadAction.LEAVE and not finished:
            self._done_charging()  # on with the mission
            return
        if (decision.action == pads.PadAction.LEAVE and finished and self._after_charge != "hold"
                and not self._idle_needs_charge(index, spare_frac=PARK_SPARE_FRAC)):
            if self.mode == AgentMode.CHARGING:
                self._done_charging()
            self._parking = self._parking_point(index)  # enough to wait away from the pad: park out of the way
            return
        # a swap, or a finished robot that must wait its turn: back off to the standoff and queue there
        if self.mode == AgentMode.READY:  # charged and idle on it: it is our pad to come back to
            self._charger, self._charge_target, self._after_charge = index, self.battery.config.target_frac, "ready"
        self._parking = self._parking_point(index, STANDOFF_M - 0.02, STANDOFF_M + 0.04)
        self._hold_off_pad = (index, self.now_s + HOLD_OFF_S)
        self.nav.leg = None
        self._set_mode(AgentMode.RETURNING, "pad given up: waiting our turn")

    def _my_turn_at(self, index: int) -> bool:
        """Is this free pad ours to take? The neediest robot near it goes first (``pads.my_turn``);
        one that has not taken it within ``pads.TURN_TIMEOUT_S`` is passed over."""
        contenders = self._near_pad(index, moving_too=True)
        if pads.my_turn(self.robot.id, self._shown_frac(), contenders):
            self._turn_wait = None
            return True
        since = self._turn_wait[1] if self._turn_wait is not None and self._turn_wait[0] == index else math.nan
        if not since <= self.now_s:  # first time (or a restarted clock)
            self._turn_wait = (index, self.now_s)
            return False
        return self.now_s - since > pads.TURN_TIMEOUT_S

    def _pad_under_us(self) -> int | None:
        x, y, _ = self.pose
        for index, charger in enumerate(self.scenario.chargers):
            if math.dist((x, y), charger.pose.xy) <= charger.pad_radius_m:
                return index
        return None

    def _parking_point(self, index: int, near_m: float = PARK_MIN_M, far_m: float = PARK_MAX_M) -> tuple[float, float]:
        """A free cell ``near_m``..``far_m`` from the pad, as far as possible from the robots waiting there."""
        grid = self.scenario.grid
        pad = self._charger_xy(index)
        waiting = [xy for xy in self._neighbours.values() if math.dist(xy, pad) <= STANDOFF_M + 0.10]
        here = grid.cell_of(*pad)
        span = int(math.ceil(far_m / grid.cell_m)) + 1
        best, best_score = pad, -math.inf
        for dr in range(-span, span + 1):
            for dc in range(-span, span + 1):
                cell = (here[0] + dr, here[1] + dc)
                if not grid.is_free(cell):
                    continue
                xy = grid.center_of(cell)
                d = math.dist(xy, pad)
                if not near_m <= d <= far_m or not self.battery.distance_m(xy, pad) < 2.0 * far_m:
                    continue
                score = min((math.dist(xy, w) for w in waiting), default=1.0) - 0.5 * d
                if score > best_score:
                    best, best_score = xy, score
        return best

    # -- the tick -------------------------------------------------------------------------

    def tick(self, frame, now_wall: float | None = None) -> tuple[float, float, bool | None]:
        """Decide this tick: (left, right wheel speeds [rad/s], gripper action or None)."""
        self.now_wall = time.monotonic() if now_wall is None else now_wall
        self.counters.ticks += 1
        if frame.time_usec / 1e6 < self.now_s - CLOCK_JUMP_BACK_S:
            self._clock_went_back(frame.time_usec / 1e6)
        self.now_s = frame.time_usec / 1e6
        s = self.vehicle.state
        s.time_boot_ms = frame.time_usec // 1000
        x, y, yaw = frame.x_m, frame.y_m, frame.yaw_rad
        self.pose = (x, y, yaw)
        s.x_m, s.y_m, s.yaw_rad = x, y, yaw
        s.vx_mps, s.vy_mps = frame.forward_mps * math.cos(yaw), frame.forward_mps * math.sin(yaw)
        s.yaw_rate_radps = frame.yaw_rate_radps
        b = frame.battery
        s.voltage_v, s.current_a, s.remaining_frac = b.voltage_v, b.current_a, b.remaining_frac
        s.energy_consumed_j, s.charge_state = b.energy_consumed_j, b.charge_state
        self.battery.update(b.voltage_v)
        energy = self.battery.energy_j
        moved = math.dist((x, y), self._last_xy)
        # only ticks of real driving teach the margin: a robot standing at a standoff jitters by a fraction of a
        # millimetre, and booking its idle draw as driving doubled every later estimate (5 mm/tick at cruise)
        if math.isfinite(self._last_energy_j) and not b.charging and moved > DRIVING_MIN_M:
            self.battery.observe(moved, max(self._last_energy_j - energy, 0.0))
        self._last_xy, self._last_energy_j = (x, y), energy
        for ack_command, ack_result in frame.acks:
            if ack_command == mavlink.MAV_CMD_DO_GRIPPER:
                self._gripper_result = ack_result
                self._gripper_holding = frame.gripper_holding

        t_sense = time.perf_counter()
        self._last_ir = frame.ir_m
        self._neighbours = self._fresh_neighbours()
        found = self.memory.sense_ir(x, y, yaw, frame.ir_m, self.now_s)
        self._ir_found = found
        if frame.jpeg and self.detector is not None:
            bgr = cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_COLOR)
            if bgr is not None:
                seen = self.memory.sense_camera(x, y, yaw, self.detector.detect(bgr[:, :, ::-1]), self.now_s,
                                                tuple(self._neighbours.values()))
                if seen:
                    self.counters.camera_detections += len(seen)
                    self._event(f"camera: obstacle {', '.join(f'({d.x_m:.2f}, {d.y_m:.2f})' for d in seen)}")
        if found:
            self.counters.detections += len(found)
        for nx, ny in self._neighbours.values():
            if math.dist((nx, ny), (x, y)) < NEIGHBOUR_RADIUS_M:
                self.memory.sense_neighbour(nx, ny, self.now_s)
        t_log = time.perf_counter()
        self.timing["perception"] += t_log - t_sense
        if self.log is not None:
            self.log.now_ns = frame.time_usec * 1000
            self.log.pose(x, y, yaw)
            if frame.jpeg:
                self.log.camera(frame.jpeg, self.now_s)
            if self.now_s - self._plan_logged_s >= 0.5:  # the plan ahead and what was detected, at 2 Hz
                self._plan_logged_s = self.now_s
                leg = self.nav.leg
                recent = [(d.x_m, d.y_m) for d in self.memory.detections if self.now_s - d.time_s <= self.memory.fade_s]
                self.log.plan(list(leg.waypoints) if leg else [], recent)
        t_decide = time.perf_counter()
        self.timing["logging"] += t_decide - t_log
        planning_before = self.nav.planning_s

        self._requests()
        if self.mode != self._logged_mode:  # changed by a command on the fleet link
            self._event(f"state {self._logged_mode.label} -> {self.mode.label}: commanded")
            self._logged_mode = self.mode
            self._phase_started_s = self.now_s
        if b.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_FAILED or (self.battery.soc_frac <= 0.002 and not b.charging):
            if self.mode != AgentMode.DEPLETED:
                self._say(mavlink.MAV_SEVERITY_EMERGENCY, "battery depleted: stopping")
                self._set_mode(AgentMode.DEPLETED, "battery flat")
            return 0.0, 0.0, None
        left, right, grip = self._step(x, y, yaw)
        planning = self.nav.planning_s - planning_before
        self.timing["planning"] += planning
        self.timing["control"] += time.perf_counter() - t_decide - planning
        st = self.vehicle.state
        hits = [(d.x_m, d.y_m) for d in self._ir_found
                if all(math.dist((d.x_m, d.y_m), n) > EPUCK.body_radius_m + 0.03 for n in self._neighbours.values())]
        evade = self.evasion.step(self.now_s, x, y, yaw, hits, frame.ir_m, math.hypot(st.vx_mps, st.vy_mps),
                                  self._blocked, self.mode in EVADE_MODES)
        if evade is not None:
            if self.evasion.count != self.counters.evasions:
                self.counters.evasions = self.evasion.count
                tx, ty = self.evasion.target or (x, y)
                self._event(f"something coming at us (bearing {self.evasion.last_bearing_deg:.0f} deg): "
                            f"out of its way to ({tx:.2f}, {ty:.2f})", 3)
            if self.nav.leg is not None:
                self.nav.leg.progress_time_s = self.now_s  # getting out of the way is not a stall
            return evade[0], evade[1], grip
        if self.now_s < self._backoff_until_s:
            if self.memory.rear_blocked:  # something behind too: stop reversing, replan from here
                self._backoff_until_s = self.now_s
                self._event("back-off stopped: obstacle behind", 3)
                return 0.0, 0.0, grip
            return -2.0, -2.0, grip  # backing away from what stopped us
        if self.memory.emergency and (left + right) > 0:
            if not self._was_emergency:
                self.counters.emergency_stops += 1
                self._emergency_since_s = self.now_s
                self._event("emergency stop: obstacle closer than the stop distance", 3)
            self._was_emergency = True
            if self.now_s - self._emergency_since_s > BACKOFF_AFTER_S and self.mode != AgentMode.DOCKING:
                self._backoff_until_s = self.now_s + BACKOFF_S
                self._emergency_since_s = self.now_s + BACKOFF_S
                self.nav.leg = None  # plan again from where the back-off leaves us
                self._event("still blocked: backing off and replanning", 3)
            return 0.0, 0.0, grip
        if self._was_emergency and not self.memory.emergency:
            self._event("emergency stop cleared: resuming")
        self._was_emergency = False
        return left, right, grip

    def bridge_lost(self, silent_s: float, url: str) -> None:
        """No tick from the robot for ``silent_s`` (wall clock): say so loudly and keep the mission."""
        self._mode_before_lost = self.mode
        mission = self.vehicle.mission
        self.vehicle.bridge_ok = False
        self._say(mavlink.MAV_SEVERITY_CRITICAL, f"bridge lost: no tick from {url} for {silent_s:.1f} s; mission "
                  f"{mission.mission_id} kept at item {mission.current + 1}/{len(mission.items)}, waiting for the robot")
        self._set_mode(AgentMode.BRIDGE_LOST, "no bridge")

    def bridge_back(self, silent_s: float) -> None:
        """Ticks again: carry on from the state the loss interrupted (a command meanwhile wins)."""
        self.vehicle.bridge_ok = True
        before = self._mode_before_lost
        if self.vehicle._mode_before_failsafe == AgentMode.BRIDGE_LOST:
            self.vehicle._mode_before_failsafe = before
        self._say(mavlink.MAV_SEVERITY_NOTICE, f"bridge back after {silent_s:.1f} s")
        self.nav.leg = None
        if self.mode == AgentMode.BRIDGE_LOST:
            if before in (AgentMode.SERVICING, AgentMode.DOCKING, AgentMode.CHARGING, AgentMode.RESUMING):
                before = AgentMode.NAVIGATING if self._after_charge != "resume" else AgentMode.RESUMING
                if self._charger is not None and self.vehicle.mission.current < len(self._items()):
                    before = AgentMode.RETURNING  # it was at a charger: go (back) there
            if not self.vehicle.state.armed:
                before = AgentMode.IDLE
            self._set_mode(before, "bridge back")

    def _clock_went_back(self, now_s: float) -> None:
        """A restarted twin: its clock starts again and the robot may stand somewhere else. Timers that
        compare against the old clock restart, what was seen is forgotten, and the leg is planned again."""
        self._event(f"bridge clock went back from {self.now_s:.1f} s to {now_s:.1f} s (twin restarted): "
                    f"replanning from the robot's pose", 3)
        self._phase_started_s = now_s
        self._backoff_until_s = self._emergency_since_s = -math.inf
        self._plan_logged_s = -math.inf
        self._last_replan_s = -math.inf
        self._last_energy_j = math.nan
        self._last_xy = (math.nan, math.nan)
        self._hold_off_pad = None
        self._parking = self._pullover = self._regrab_xy = None
        self._gripper_sent = False
        self.nav.leg = None
        self.memory.seen_s[:] = -math.inf
        self.memory.camera_seen_s[:] = -math.inf
        self.memory.neighbour_seen_s[:] = -math.inf
        self.memory.detections = []
        self.evasion = Evasion(self.scenario.grid)
        if self.carrying:
            self._load_left_behind()

    def _load_left_behind(self) -> None:
        """A new world has the load back where it was picked up: go back to that pick-up (its waypoint and grab)."""
        mission = self.vehicle.mission
        items = self._items()
        grabs = [k for k in range(min(mission.current, len(items)) - 1, -1, -1)
                 if items[k].command == mavlink.MAV_CMD_DO_GRIPPER and items[k].param2 == mavlink.GRIPPER_ACTION_GRAB]
        self.carrying = False
        if not grabs:
            return
        back = grabs[0] - 1 if grabs[0] > 0 and items[grabs[0] - 1].command == mavlink.MAV_CMD_NAV_WAYPOINT else grabs[0]
        mission.reached -= set(range(back, mission.current))
        self._say(mavlink.MAV_SEVERITY_WARNING, f"the twin restarted while we carried a load: it is back at its pick-up; "
                  f"back to item {back + 1}")
        mission.set_current(back)
        if self._resume_item is not None:
            self._resume_item = back
        if self.mode in (AgentMode.SERVICING, AgentMode.RESUMING):
            self._set_mode(AgentMode.NAVIGATING, f"back to item {back + 1}")

    def _requests(self) -> None:
        for name, value in self.vehicle.requests:
            if name == "mission_start":
                self.nav.leg = None
                self._parking = None
                self._resume_item = None
            elif name == "rtl":
                self._go_charge(self._home_index(), self.battery.config.target_frac, after="ready", why="return commanded")
            elif name == "disarm":
                self.nav.leg = None
            elif name == "failsafe" and value == 1.0:  # return
                self._go_charge(self._home_index(), self.battery.config.target_frac, after="hold", why="link lost")
            elif name in ("set_mode", "manual", "hold"):
                self.nav.leg = None
                self._parking = None
            elif name == "param":
                self._apply_params()
        self.vehicle.requests.clear()

    def _apply_params(self) -> None:
        """Take the run-time settings from the vehicle's parameters (``agent.params``)."""
        params = self.vehicle.params
        self.nav.speed_frac = min(1.0, params["CRUISE_SPEED"] / EPUCK.max_speed_mps)
        self.battery.config.reserve_frac = params["BATT_RESERVE"] / 100.0
        self.battery.config.target_frac = params["BATT_CHRG_TGT"] / 100.0
        self.memory.stop_m = params["AVOID_STOP_M"]
        self._yield_m = params["AVOID_YIELD_M"]

    def _go_charge(self, index: int, target: float, after: str, why: str) -> None:
        self._charger = index
        self._charge_target = target
        self._after_charge = after
        self.nav.leg = None
        self._set_mode(AgentMode.RETURNING, f"{why}: to charger {self.scenario.chargers[index].id}")

    def _blocked(self):
        return self.memory.blocked(self.now_s, clear_around=self.pose[:2], camera=not self._camera_distrusted)

    def _watch_leg(self, goal) -> None:
        """Camera-only detections that keep a leg from finishing are left out for the rest of it.

        The ViT flags static things at a wrong range now and then (a post seen through a
        gap, a wall beyond a corner); near such a place the leg livelocks: a phantom on the
        route, a detour, the phantom fades, back again. After ``CAMERA_DISTRUST_REPLANS``
        avoidance replans on one leg, IR, neighbours, the emergency stop and the evasion
        guard it alone."""
        if goal != self._leg_goal:
            self._leg_goal, self._camera_distrusted = goal, False
            self._leg_replans_base = self.nav.stats.replans_avoid
        elif not self._camera_distrusted and self.nav.stats.replans_avoid - self._leg_replans_base >= CAMERA_DISTRUST_REPLANS:
            self._camera_distrusted = True
            self._event(f"camera detections keep blocking the leg to ({goal[0]:.2f}, {goal[1]:.2f}): "
                        f"going on IR alone for it", 3)

    def _drive_leg(self, goal, tolerance: float = 0.025) -> tuple[float, float, bool]:
        x, y, yaw = self.pose
        self._watch_leg(goal)
        blocked = self._blocked()
        if self.nav.leg is None or self.nav.leg.goal != goal:
            self.nav.start_leg((x, y), goal, blocked, self.now_s, tolerance)
            self._event(f"leg to ({goal[0]:.2f}, {goal[1]:.2f}) planned by {self.nav.leg.planner}")
        if self.actor is None and self._yield(x, y, yaw):
            if self.nav.leg is not None:
                self.nav.leg.progress_time_s = self.now_s  # waiting is not a stall
            return self._yield_command[0], self._yield_command[1], False
        if self.mode in (AgentMode.NAVIGATING, AgentMode.RESUMING):
            people = self.memory.blocked(self.now_s, clear_around=(x, y), camera=not self._camera_distrusted,
                                         neighbours=False)
        else:  # to a charger: a robot on the pad is the queue's business, not a wait at the goal
            people = np.zeros_like(blocked)
        left, right, arrived = self.nav.follow(x, y, yaw, self.now_s, blocked, people)
        if self.actor is not None and not arrived and self.nav.leg is not None:
            near = {nid: xy for nid, xy in self._neighbours.items() if math.dist(xy, (x, y)) < NEIGHBOUR_RADIUS_M}
            # the actor is for traffic: a robot seen coming toward us since it came near. One standing (parked,
            # charging, not started yet) or driving away is an obstacle, which the planner goes round: the actor swung
            # wide into a shelf corner next to a robot that was starting off the other way. Traffic stays traffic
            # when it stops (two robots face to face in a corridor both stop: the actor gets them past each other,
            # the planner alone would wait forever)
            coming = {nid for nid in self._moving_neighbours & set(near)
                      if self.vehicle.neighbours[nid].vx_mps * (x - near[nid][0])
                      + self.vehicle.neighbours[nid].vy_mps * (y - near[nid][1]) > 0}
            self._traffic = {nid for nid in self._traffic if nid in near} | coming
            if near and self._traffic:
                left, right = self._actor_wheels(near, self.nav.leg.waypoints[0])  # its trained speeds: not CRUISE_SPEED
                self.counters.actor_ticks += 1
        return left, right, arrived

    def _actor_wheels(self, near: dict[int, tuple[float, float]], waypoint: tuple[float, float]) -> tuple[float, float]:
        """The MADDPG actor's wheel command from the coop-local observation (own row first)."""
        x, y, yaw = self.pose
        s = self.vehicle.state
        ids = list(near)
        vel = [(s.vx_mps, s.vy_mps)] + [(self.vehicle.neighbours[i].vx_mps, self.vehicle.neighbours[i].vy_mps) for i in ids]
        xy = [(x, y)] + [near[i] for i in ids]
        n = len(xy)
        ir = np.full((n, 8), np.inf)
        ir[0] = self._last_ir
        obs = build_coop_observation(COOP_V1, np.array(xy), np.array([yaw] + [0.0] * (n - 1)), np.array(vel),
                                     np.array([math.hypot(s.vx_mps, s.vy_mps)] + [0.0] * (n - 1)),
                                     np.array([s.yaw_rate_radps] + [0.0] * (n - 1)), ir,
                                     np.array([waypoint] + [xy[i] for i in range(1, n)]))
        return self.actor.wheel_speeds_radps(obs[0])

    def _yield(self, x: float, y: float, yaw: float) -> bool:
        """Give way to a lower-id neighbour coming close: pull over to the side, wait until it has passed.

        Returns True while yielding (the caller then uses ``self._yield_command``).
        """
        others = {nid: xy for nid, xy in self._neighbours.items()  # a parked or charging robot is an obstacle, not traffic
                  if nid < self.robot.id and nid in self._moving_neighbours and math.dist(xy, (x, y)) < self._yield_m}
        held = self._yield_to
        if (not others and self._pullover is not None and held in self._neighbours
                and math.dist(self._neighbours[held], (x, y)) < self._yield_m + YIELD_HOLD_EXTRA_M
                and self.now_s - self._yield_since_s < YIELD_HOLD_MAX_S):
            # the robot we pulled over for may stop to replan round us: stay aside until it has gone by (it
            # used to count as parked the moment it stopped, we pulled back into its way, and both waited forever)
            others = {held: self._neighbours[held]}
        if not others:
            if self._pullover is not None:
                self._event("right of way given: continuing")
            self._pullover = None
            return False
        nid = min(others, key=lambda k: math.dist(others[k], (x, y)))
        if self._pullover is None:
            self.counters.yields += 1
            self._yield_to, self._yield_since_s = nid, self.now_s
            self._pullover = self._pullover_point(x, y, others[nid])
            self._event(f"yielding to robot {nid}: pulling over to ({self._pullover[0]:.2f}, {self._pullover[1]:.2f})")
        if math.dist((x, y), self._pullover) > 0.015:
            self._yield_command = steer_to(x, y, yaw, *self._pullover, speed_frac=0.5, slow_within_m=0.03)
        else:
            self._yield_command = (0.0, 0.0)
        return True

    def _make_way(self, x: float, y: float, yaw: float) -> tuple[float, float] | None:
        """A robot with nothing to do is in the way of those at work: it leaves a pad another
        robot waits for, once it holds the reserve it keeps for itself (``agent.pads``, rule 2;
        until then, and while nobody waits, it stays on the pad: charged, it neither drains nor
        drives), and off a pad it pulls over for a robot driving toward it (a finished robot must
        not sit on a drop zone or in an aisle). Wheel speeds while moving, else None."""
        pad = self._pad_under_us() if self._parking is None else None
        if pad is not None:
            decision = self._pad_decision(pad)
            if decision.action == pads.PadAction.KEEP:
                return None  # on the pad, the queue rule decides; a robot coming here waits at the standoff
            self._give_up_pad(pad, decision)
            if self.mode != AgentMode.READY:
                return 0.0, 0.0  # queued at the standoff: the RETURNING branch drives from the next tick
            self._event(f"leaving pad {self.scenario.chargers[pad].id} free: parking at "
                        f"({self._parking[0]:.2f}, {self._parking[1]:.2f})")
        if self._parking is None:
            coming = {}
            for nid, (nx, ny) in self._neighbours.items():
                n = self.vehicle.neighbours[nid]
                d = math.dist((nx, ny), (x, y))
                if nid in self._moving_neighbours and d < self._yield_m and n.vx_mps * (x - nx) + n.vy_mps * (y - ny) > 0:
                    coming[nid] = (nx, ny)
            if coming:
                nid = min(coming, key=lambda k: math.dist(coming[k], (x, y)))
                self._parking = self._pullover_point(x, y, coming[nid])
                self.counters.yields += 1
                self._event(f"robot {nid} coming: making way to ({self._parking[0]:.2f}, {self._parking[1]:.2f})")
        return self._to_parking(x, y, yaw)

    def _to_parking(self, x: float, y: float, yaw: float) -> tuple[float, float] | None:
        """Wheel speeds toward ``self._parking`` while it is set and not reached (then cleared), else None."""
        if self._parking is None:
            return None
        if math.dist((x, y), self._parking) > 0.015:
            return steer_to(x, y, yaw, *self._parking, speed_frac=0.5, slow_within_m=0.03)
        self._parking = None
        return None

    def _pullover_point(self, x: float, y: float, other: tuple[float, float]) -> tuple[float, float]:
        """The free cell near us farthest to the side of the line toward the other robot."""
        grid = self.scenario.grid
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

    def _step(self, x: float, y: float, yaw: float) -> tuple[float, float, bool | None]:
        mode = self.mode
        mission = self.vehicle.mission
        items = self._items()
        if mode == AgentMode.READY and self.vehicle.state.armed and math.isfinite(self.battery.soc_frac):
            making_way = self._make_way(x, y, yaw)
            if making_way is not None:
                return making_way[0], making_way[1], None
            if (self.mode == AgentMode.READY and self._pad_under_us() is None
                    and self.now_s - self._phase_started_s > IDLE_SETTLE_S):
                nearest = min(range(len(self.scenario.chargers)),
                              key=lambda i: self.battery.distance_m((x, y), self._charger_xy(i)))
                if self._idle_needs_charge(nearest):
                    # waiting here much longer would leave too little to outwait a queue at the pad: charge now
                    self._go_charge(nearest, self.battery.config.target_frac, after="ready", why="idle, battery low")
            return 0.0, 0.0, None
        if mode == AgentMode.PAUSED and self.vehicle.state.armed and math.isfinite(self.battery.soc_frac) \
                and self._pad_under_us() is None and self.now_s - self._phase_started_s > IDLE_SETTLE_S:
            nearest = min(range(len(self.scenario.chargers)),
                          key=lambda i: self.battery.distance_m((x, y), self._charger_xy(i)))
            if self._idle_needs_charge(nearest):  # holding longer would strand it: as a battery failsafe would
                self._go_charge(nearest, self.battery.config.target_frac, after="ready", why="holding, battery low")
            return 0.0, 0.0, None
        if mode in (AgentMode.BOOT, AgentMode.IDLE, AgentMode.READY, AgentMode.FAILSAFE_HOLD, AgentMode.DEPLETED,
                    AgentMode.PAUSED):
            return 0.0, 0.0, None
        if mode == AgentMode.NAVIGATING:
            if mission.current >= len(items):
                self._say(mavlink.MAV_SEVERITY_INFO, f"mission {mission.mission_id} complete")
                if self.battery.soc_frac < self.battery.config.topup_below_frac:
                    self._go_charge(self._home_index(), self.battery.config.target_frac, after="ready",
                                    why="mission complete, battery low")
                else:
                    self._set_mode(AgentMode.READY, "mission complete")
                return 0.0, 0.0, None
            item = items[mission.current]
            if item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
                if self._battery_low(mission.current):
                    return 0.0, 0.0, None
                left, right, arrived = self._drive_leg((item.x_m, item.y_m))
                if arrived:
                    self._set_mode(AgentMode.SERVICING, f"item {mission.current + 1} reached")
                return left, right, None
            if item.command == mavlink.MAV_CMD_DO_GRIPPER:
                self._gripper_sent = False
                self._gripper_tries = self._regrabs = 0
                self._regrab_xy = None
                self._set_mode(AgentMode.SERVICING, f"item {mission.current + 1}: gripper")
                return 0.0, 0.0, None
            if item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._go_charge(self._home_index(), self.battery.config.target_frac, after="next", why=f"item {mission.current + 1}")
                return 0.0, 0.0, None
            if item.command == MAV_CMD_DOCK_AND_CHARGE:
                self._go_charge(int(item.param1), item.param2 / 100.0, after="next", why=f"item {mission.current + 1}")
                return 0.0, 0.0, None
        if mode == AgentMode.SERVICING:
            item = items[mission.current] if mission.current < len(items) else None
            if item is None:
                self._set_mode(AgentMode.READY, "mission complete")
                return 0.0, 0.0, None
            if item.command == mavlink.MAV_CMD_DO_GRIPPER:
                grab = item.param2 == mavlink.GRIPPER_ACTION_GRAB
                if self._regrab_xy is not None:  # closing in on the pick point before trying again
                    left, right, arrived = self._drive_leg(self._regrab_xy, tolerance=REGRAB_TOLERANCE_M)
                    if not arrived:
                        return left, right, None
                    self._regrab_xy = None
                    self.nav.leg = None
                if not self._gripper_sent:
                    self._gripper_sent = True
                    self._gripper_result = None
                    self._phase_started_s = self.now_s
                    return 0.0, 0.0, grab
                if self._gripper_result is None and self.now_s - self._phase_started_s < GRIPPER_WAIT_S:
                    return 0.0, 0.0, None
                if self._gripper_result is None and self._gripper_tries < GRIPPER_TRIES:  # command or ACK lost: again
                    self._gripper_tries += 1
                    self._gripper_sent = False
                    return 0.0, 0.0, None
                if self._gripper_result is not None and self._gripper_result != mavlink.MAV_RESULT_ACCEPTED \
                        and self._gripper_holding is grab:
                    # refused, yet the gripper is already as this item wants it: the command ran before a restart
                    self._event(f"item {mission.current + 1}: gripper already {'holding' if grab else 'empty'}: "
                                f"counted done (the robot's gripper state)", 3)
                    self._gripper_result = mavlink.MAV_RESULT_ACCEPTED
                previous = items[mission.current - 1] if mission.current > 0 else None
                if (grab and self._gripper_result not in (None, mavlink.MAV_RESULT_ACCEPTED) and self._regrabs < REGRABS
                        and previous is not None and previous.command == mavlink.MAV_CMD_NAV_WAYPOINT):
                    self._regrabs += 1
                    self._regrab_xy = (previous.x_m, previous.y_m)
                    self._gripper_sent = False
                    self._event(f"item {mission.current + 1}: grab failed; closing in on the pick point to try again", 3)
                    return 0.0, 0.0, None
                if self._gripper_result != mavlink.MAV_RESULT_ACCEPTED:
                    self._gripper_failed(grab)
                    return 0.0, 0.0, None
                self.carrying = grab
                self._finish_item()
                return 0.0, 0.0, None
            if item.command == mavlink.MAV_CMD_NAV_WAYPOINT:  # a hold must be still, at the point, for its whole time
                if math.dist((x, y), (item.x_m, item.y_m)) > SERVICE_DRIFT_M:
                    self._event(f"item {mission.current + 1}: pushed off the point; going back", 3)
                    self.nav.leg = None
                    self._set_mode(AgentMode.NAVIGATING, f"item {mission.current + 1}: back to the point")
                    return 0.0, 0.0, None
                if math.hypot(self.vehicle.state.vx_mps, self.vehicle.state.vy_mps) > HOLD_STILL_MPS:
                    self._phase_started_s = self.now_s  # bumped: the hold starts again
            if self.now_s - self._phase_started_s >= item.param1 + SERVICE_MARGIN_S:
                self._finish_item()
                self._maybe_topup()
            return 0.0, 0.0, None
        if mode in (AgentMode.RETURNING, AgentMode.DOCKING):
            index = self._charger if self._charger is not None else self._home_index()
            pad = self._charger_xy(index)
            if mode == AgentMode.RETURNING:
                if (self._parking is not None and self._hold_off_pad is None and not self._pad_taken(index)
                        and self._my_turn_at(index)):
                    self._parking = None  # we were backing off a pad that is free now, and ours to take
                leaving = self._to_parking(x, y, yaw)  # off the pad we gave up, to the standoff
                if leaving is not None:
                    return leaving[0], leaving[1], None
                hold = self._hold_off_pad
                taken = self._pad_taken(index)
                if hold is not None and (taken or self.now_s > hold[1] or hold[0] != index):
                    self._hold_off_pad = hold = None  # the other robot is on it (or never came)
                taken = taken or hold is not None
                # a free pad beats a queue, even when the ground assigned this one; not when the robot on this
                # one holds so much more than we do that it will make way for us soon (``pads.divert_worthwhile``)
                if taken and pads.divert_worthwhile(self._shown_frac(), self._pad_holder_frac(index),
                                                    finished=self._finished(), gave_it_up=hold is not None):
                    other = self._free_reachable_charger(index)
                    if other is not None:
                        self._charger = index = other
                        pad = self._charger_xy(index)
                        self.nav.leg = None
                        self._event(f"charger taken: going to {self.scenario.chargers[other].id} instead")
                        taken = False
                near = math.dist((x, y), pad) < STANDOFF_M + 0.03
                if taken:
                    self._turn_wait = None
                elif near and not self._my_turn_at(index):
                    taken = True  # free, but a needier robot next to it goes first
                if taken and near:
                    if math.dist((x, y), pad) < STANDOFF_TOO_CLOSE_M and self._pad_taken(index):
                        # so close to the robot on the pad that it could not get out
                        self._parking = self._parking_point(index, STANDOFF_M - 0.02, STANDOFF_M + 0.04)
                        self._event(f"too close to the taken pad: backing off to ({self._parking[0]:.2f}, "
                                    f"{self._parking[1]:.2f})")
                    return 0.0, 0.0, None  # wait our turn at the standoff
                if taken:
                    # to a free spot on the standoff ring, not to the pad: the robot on it blocks the pad's cell, and a
                    # leg to a blocked goal is a wait where it was (a queued robot ran flat 40 cm from the pad)
                    if self._standoff_goal is None or self._standoff_goal[0] != index:
                        self._standoff_goal = (index, self._parking_point(index, STANDOFF_M - 0.04, STANDOFF_M + 0.01))
                    left, right, arrived = self._drive_leg(self._standoff_goal[1], tolerance=0.03)
                    return (0.0, 0.0, None) if arrived else (left, right, None)
                self._standoff_goal = None
                left, right, arrived = self._drive_leg(pad, tolerance=0.03)
                if arrived and not taken:
                    self._set_mode(AgentMode.DOCKING, f"at charger {self.scenario.chargers[index].id}")
                return left, right, None
            if math.dist((x, y), pad) > DOCK_TOLERANCE_M:
                if self.now_s - self._phase_started_s > DOCK_GIVE_UP_S and not self.mode_redock:
                    self._event("docking blocked: backing out to try again", 3)
                    self._backoff_until_s = self.now_s + 2 * BACKOFF_S
                    self.nav.leg = None
                    self._set_mode(AgentMode.RETURNING, "docking blocked")
                    return 0.0, 0.0, None
                left, right = steer_to(x, y, yaw, *pad, speed_frac=0.3, slow_within_m=0.03)
                return left, right, None
            if getattr(self, "mode_redock", False):
                self.mode_redock = False
                self.vehicle.state.mode = AgentMode.CHARGING
                return 0.0, 0.0, None
            self.counters.charges += 1
            self._set_mode(AgentMode.CHARGING, f"docked, charging to {self._charge_target:.0%}")
            return 0.0, 0.0, None
        if mode == AgentMode.CHARGING:
            index = self._charger if self._charger is not None else self._home_index()
            if math.dist((x, y), self._charger_xy(index)) > 0.025:
                self.mode_redock = True
                self.vehicle.state.mode = AgentMode.DOCKING  # crept off the pad centre: settle again, quietly
                return 0.0, 0.0, None
            charging = self.vehicle.state.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_CHARGING
            decision = self._pad_decision(index)
            if decision.action != pads.PadAction.KEEP:  # leave for work or to park, or swap and wait our turn
                self._give_up_pad(index, decision)
                return 0.0, 0.0, None
            if self.battery.soc_frac >= self._charge_target - 1e-3 or (
                    not charging and self.now_s - self._phase_started_s > CHARGE_WAIT_S and self.battery.soc_frac > 0.98):
                self._done_charging()
            elif not charging and self.now_s - self._phase_started_s > CHARGE_WAIT_S * 3:
                self._say(mavlink.MAV_SEVERITY_WARNING, "not charging on the pad: backing off to wait")
                self.nav.leg = None
                self._set_mode(AgentMode.RETURNING, "pad busy")
            return 0.0, 0.0, None
        if mode == AgentMode.RESUMING:
            target = self._resume_item
            if target is None or target >= len(items):
                self._set_mode(AgentMode.NAVIGATING, "resume")
                return 0.0, 0.0, None
            self._set_mode(AgentMode.NAVIGATING, f"resuming at item {target + 1}")
            return 0.0, 0.0, None
        return 0.0, 0.0, None

    def _gripper_failed(self, grab: bool) -> None:
        """A gripper item that did not work is given up, never reported reached. A failed grab takes the
        drop that went with it along (the waypoint to the drop zone and the release): there is nothing to carry
        there. A failed release keeps the load and goes on (the twin judges the task)."""
        mission = self.vehicle.mission
        items = self._items()
        first = mission.current
        skipped = [first]
        if grab:
            for seq in range(first + 1, len(items)):
                item = items[seq]
                if item.command not in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_DO_GRIPPER):
                    break  # a charge stop: the drop was before it, or there is none
                skipped.append(seq)
                if item.command == mavlink.MAV_CMD_DO_GRIPPER and item.param2 != mavlink.GRIPPER_ACTION_GRAB:
                    break  # the release that went with the grab
                if item.command == mavlink.MAV_CMD_DO_GRIPPER:
                    skipped.pop()  # the next task's grab: the drop was not there
                    skipped.pop()  # ... nor its pick waypoint
                    break
        what = "failed" if self._gripper_result is not None else "gave no answer"
        self._say(mavlink.MAV_SEVERITY_ERROR, f"item {first + 1}: {'grab' if grab else 'release'} {what}; giving up "
                  f"item{'s' if len(skipped) > 1 else ''} {', '.join(map(str, skipped))}")
        mission.give_up(skipped)
        self._set_mode(AgentMode.NAVIGATING, f"item {first + 1} given up")

    def _finish_item(self) -> None:
        mission = self.vehicle.mission
        mission.item_reached(mission.current)
        self._set_mode(AgentMode.NAVIGATING, f"item {mission.current} done")

    def _done_charging(self) -> None:
        mission = self.vehicle.mission
        after = self._after_charge
        self._event(f"charged to {self.battery.soc_frac:.0%}")
        if after == "next":
            mission.item_reached(mission.current)
            self._set_mode(AgentMode.NAVIGATING, "charge stop done")
        elif after == "resume":
            self._set_mode(AgentMode.RESUMING, f"back to item {'?' if self._resume_item is None else self._resume_item + 1}")
        elif after == "hold":
            self._set_mode(AgentMode.FAILSAFE_HOLD, "charged; holding until the link is back")
        else:
            self._set_mode(AgentMode.READY, "charged")
        self._charger = None

    def _remaining(self, from_item: int) -> tuple[list[tuple[float, float]], float]:
        points, service = [], 0.0
        for item in self._items()[from_item:]:
            if item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
                points.append((item.x_m, item.y_m))
                service += item.param1
            elif item.command in (MAV_CMD_DOCK_AND_CHARGE, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH):
                break  # a charge stop ahead: only the way to it has to be covered
        return points, service

    def _needed_for(self, item_index: int, charger_index: int) -> float:
        """Energy [J] to reach item ``item_index`` (if it is a point), serve it, and reach the charger."""
        items = self._items()
        item = items[item_index] if item_index < len(items) else None
        if item is None or item.command != mavlink.MAV_CMD_NAV_WAYPOINT:
            return 0.0
        return self.battery.needed_j(self.pose[:2], [(item.x_m, item.y_m)], item.param1, self._charger_xy(charger_index))

    def _go_on_frac(self, spare_frac: float = GO_ON_SPARE_FRAC) -> float:
        """The charge [fraction] from which we can carry on with what comes next (reach the next item,
        serve it and reach a charger with the reserve) with ``spare_frac`` to spare; 0 with nothing to
        carry on with."""
        after = self._after_charge
        if after == "resume" and self._resume_item is not None:
            item = self._resume_item
        elif after == "next":
            item = self.vehicle.mission.current + 1
        else:
            return 0.0
        needed_j = self._needed_for(item, self._charger_for_return())
        return needed_j / self.battery.capacity_j + self.battery.config.reserve_frac + spare_frac

    def _battery_low(self, item_index: int) -> bool:
        """Turn back now if going on to item ``item_index`` would leave too little to reach a charger."""
        if self.battery.soc_frac >= 0.97:
            return False  # full: nothing to gain by charging first
        index = self._charger_for_return()
        needed = self._needed_for(item_index, index)
        if not self.battery.must_charge(needed):
            return False
        self.counters.battery_returns += 1
        self._resume_item = item_index
        self._say(mavlink.MAV_SEVERITY_WARNING, f"battery {self.battery.soc_frac:.0%}: item {item_index + 1} and the way "
                  f"to a charger need {needed:.0f} J; charging first")
        self._go_charge(index, self._needed_target(item_index), after="resume", why="battery low")
        return True

    def _needed_target(self, item_index: int) -> float:
        """Charge enough to finish the mission from the charger with the reserve and 10 % to spare,
        but never above the battery-sparing target."""
        points, service = self._remaining(item_index)
        index = self._charger_for_return()
        pad = self._charger_xy(index)
        needed = self.battery.needed_j(pad, points, service, pad)
        config = self.battery.config
        wanted = needed / self.battery.capacity_j + config.reserve_frac + 0.10
        # the battery-sparing window unless the rest of the mission needs more (then as much as it needs)
        return min(1.0, max(min(config.target_frac, wanted) if wanted <= config.target_frac else wanted,
                            self.battery.soc_frac + 0.02))

    def _maybe_topup(self) -> None:
        config = self.battery.config
        if self.battery.soc_frac >= config.topup_below_frac:
            return
        x, y, _ = self.pose
        for index, charger in enumerate(self.scenario.chargers):
            if math.dist((x, y), charger.pose.xy) <= config.topup_within_m and not self._pad_taken(index):
                self.counters.topups += 1
                self._resume_item = self.vehicle.mission.current
                target = self._needed_target(self.vehicle.mission.current)
                if target <= self.battery.soc_frac + 0.02:
                    return  # enough for the rest already: no top-up needed
                self._go_charge(index, target, after="resume", why="top-up next to a free charger")
                return
