"""The mission state machine: one handler per ``AgentMode``, looked up in ``HANDLERS`` every tick.

| state (``AgentMode``) | does | leaves for |
| --- | --- | --- |
| BOOT | loads the scenario and models, opens the links | IDLE |
| IDLE (disarmed) | wheels stopped | READY (armed) |
| READY (armed) | holds, waiting for ``MISSION_START``; makes way, and goes to charge when idle and low | NAVIGATING (start), RETURNING (RTL, battery low, pad given up) |
| NAVIGATING to item k | plans and follows the leg to item k's point; checks the battery every tick | SERVICING (arrived), RETURNING (battery low), FAILSAFE_HOLD |
| SERVICING item k | holds the service time, or runs the gripper and waits for its ACK | NAVIGATING (item k+1), READY (mission done), RETURNING (top-up next to a free charger) |
| RETURNING to charge | leg to the charger (the mission's next assigned one, else home); waits at a standoff while the pad is taken | DOCKING |
| DOCKING | fine approach onto the pad | CHARGING |
| CHARGING | stopped on the pad until the charge reaches the target | RESUMING (a mission was interrupted), NAVIGATING (the item was a charge stop), READY |
| RESUMING | leg back to the interrupted item | NAVIGATING |
| PAUSED | mode HOLD (or DO_PAUSE_CONTINUE): wheels stopped, the mission kept; charges if it must | NAVIGATING (mode AUTO resumes at the current item), RETURNING |
| FAILSAFE_HOLD | link lost (action hold) or commanded: wheels stopped | the state before, when the link is back |
| BRIDGE_LOST | no tick from the robot: nothing to drive (``AgentCore.bridge_lost``) | the state before, when ticks are back |
| DEPLETED | battery flat: nothing moves | (never) |

A handler takes the core and its pose this tick and returns the tick's command (left, right wheel
speeds [rad/s], gripper action or None); it changes mode only through ``AgentCore._set_mode``. The
pad queue (RETURNING's driving, and what happens on a pad someone waits for) is
``agent.charger_queue``'s, when to charge and how far ``agent.battery_policy``'s, getting past other
robots ``agent.traffic``'s. Texts number items as a GCS shows them (the mission's first item is
item 1, item 0 being home on the wire). ``MISSION_ITEM_REACHED`` is sent when an item is *done*
(after its service time or its gripper ACK) and ``MISSION_CURRENT`` then names the next one.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

from models.fleet import AgentMode
from models.kinematics import steer_to
from models.mavlink_io import mavlink
from models.mission_items import MAV_CMD_DOCK_AND_CHARGE, MissionItem

from agent import pads

if TYPE_CHECKING:
    from agent.core import AgentCore

Command = tuple[float, float, bool | None]  # left, right wheel speeds [rad/s], gripper (True: grab) or None
Handler = Callable[["AgentCore", float, float, float], Command]  # (core, x [m], y [m], yaw [rad]) -> command
STOP: Command = (0.0, 0.0, None)

DOCK_TOLERANCE_M = 0.012
OFF_PAD_M = 0.025  # charging this far off the pad centre: settle on it again
DOCK_GIVE_UP_S = 12.0  # a fine approach that has not reached the pad by then backs out and tries again
DOCK_BACKOFF_S = 1.0  # [s] ... reversing this long (twice the emergency stop's back-off, ``agent.core``)
GRIPPER_WAIT_S = 1.0
GRIPPER_TRIES = 2  # resend a gripper command that got no answer this many times
REGRABS = 2  # after a failed grab, close in on the pick point and try again this many times
REGRAB_TOLERANCE_M = 0.012
CHARGE_WAIT_S = 2.0
SERVICE_DRIFT_M = 0.04  # pushed farther than this off a hold point: drive back to it
HOLD_STILL_MPS = 0.015  # moving faster than this during a hold starts the hold again
SERVICE_MARGIN_S = 0.25  # hold a little past the service time, so the hold is complete whatever the tick phase
IDLE_SETTLE_S = 2.0  # armed and idle this long before it goes to charge on its own (a start usually follows the arm)


def hold_still(core: AgentCore, x: float, y: float, yaw: float) -> Command:
    """BOOT, IDLE, FAILSAFE_HOLD, BRIDGE_LOST, DEPLETED: wheels stopped."""
    return STOP


def _idle_and_settled(core: AgentCore) -> bool:
    """Armed, the charge known, off the pads and in this mode for ``IDLE_SETTLE_S``: charging on its own may be due."""
    return (core.vehicle.state.armed and math.isfinite(core.battery.soc_frac) and core.queue.pad_under_us() is None
            and core.now_s - core._phase_started_s > IDLE_SETTLE_S)


def ready(core: AgentCore, x: float, y: float, yaw: float) -> Command:
    """Armed and waiting for a start: out of the others' way (``Traffic.make_way``), and to charge when low."""
    if not (core.vehicle.state.armed and math.isfinite(core.battery.soc_frac)):
        return STOP
    making_way = core.traffic.make_way(x, y, yaw)
    if making_way is not None:
        return making_way[0], making_way[1], None
    if core.mode == AgentMode.READY and _idle_and_settled(core):  # making way may have given a pad up (RETURNING)
        # waiting here much longer would leave too little to outwait a queue at the pad: charge now
        core.battery_policy.charge_if_idle_low(x, y, "idle, battery low")
    return STOP


def paused(core: AgentCore, x: float, y: float, yaw: float) -> Command:
    """Held by the operator: wheels stopped, the mission kept; to charge when holding longer would strand it."""
    if _idle_and_settled(core):  # as a battery failsafe would
        core.battery_policy.charge_if_idle_low(x, y, "holding, battery low")
    return STOP


def navigating(core: AgentCore, x: float, y: float, yaw: float) -> Command:
    """On to the current item: drive to a point, start a gripper item, or go to charge for a charge stop."""
    mission = core.vehicle.mission
    items = core._items()
    config = core.battery.config
    if mission.current >= len(items):
        core._say(mavlink.MAV_SEVERITY_INFO, f"mission {mission.mission_id} complete")
        if core.battery.soc_frac < config.topup_below_frac:
            core._go_charge(core._home_index(), config.target_frac, after="ready", why="mission complete, battery low")
        else:
            core._set_mode(AgentMode.READY, "mission complete")
        return STOP
    item = items[mission.current]
    if item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
        if core.battery_policy.battery_low(mission.current):
            return STOP
        left, right, arrived = core._drive_leg((item.x_m, item.y_m))
        if arrived:
            core._set_mode(AgentMode.SERVICING, f"item {mission.current + 1} reached")
        return left, right, None
    if item.command == mavlink.MAV_CMD_DO_GRIPPER:
        core._gripper_sent = False
        core._gripper_tries = core._regrabs = 0
        core._regrab_xy = None
        core._set_mode(AgentMode.SERVICING, f"item {mission.current + 1}: gripper")
        return STOP
    if item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        core._go_charge(core._home_index(), config.target_frac, after="next", why=f"item {mission.current + 1}")
        return STOP
    if item.command == MAV_CMD_DOCK_AND_CHARGE:
        core._go_charge(int(item.param1), item.param2 / 100.0, after="next", why=f"item {mission.current + 1}")
        return STOP
    return STOP


def servicing(core: AgentCore, x: float, y: float, yaw: float) -> Command:
    """The current item at its place: a gripper item (``_gripper``), or a hold for its service time."""
    mission = core.vehicle.mission
    items = core._items()
    item = items[mission.current] if mission.current < len(items) else None
    if item is None:
        core._set_mode(AgentMode.READY, "mission complete")
        return STOP
    if item.command == mavlink.MAV_CMD_DO_GRIPPER:
        return _gripper(core, item)
    if item.command == mavlink.MAV_CMD_NAV_WAYPOINT:  # a hold must be still, at the point, for its whole time
        if math.dist((x, y), (item.x_m, item.y_m)) > SERVICE_DRIFT_M:
            core._event(f"item {mission.current + 1}: pushed off the point; going back", 3)
            core.nav.leg = None
            core._set_mode(AgentMode.NAVIGATING, f"item {mission.current + 1}: back to the point")
            return STOP
        if math.hypot(core.vehicle.state.vx_mps, core.vehicle.state.vy_mps) > HOLD_STILL_MPS:
            core._phase_started_s = core.now_s  # bumped: the hold starts again
    if core.now_s - core._phase_started_s >= item.param1 + SERVICE_MARGIN_S:
        _finish_item(core)
        core.battery_policy.maybe_topup()
    return STOP


def _gripper(core: AgentCore, item: MissionItem) -> Command:
    """A gripper item: send the command, wait for its ACK (resend when none comes), close in on the pick point
    and grab again after a failed grab; done when accepted, given up when not (``_gripper_failed``)."""
    mission = core.vehicle.mission
    items = core._items()
    grab = item.param2 == mavlink.GRIPPER_ACTION_GRAB
    if core._regrab_xy is not None:  # closing in on the pick point before trying again
        left, right, arrived = core._drive_leg(core._regrab_xy, tolerance=REGRAB_TOLERANCE_M)
        if not arrived:
            return left, right, None
        core._regrab_xy = None
        core.nav.leg = None
    if not core._gripper_sent:
        core._gripper_sent = True
        core._gripper_result = None
        core._phase_started_s = core.now_s
        return 0.0, 0.0, grab
    if core._gripper_result is None and core.now_s - core._phase_started_s < GRIPPER_WAIT_S:
        return STOP
    if core._gripper_result is None and core._gripper_tries < GRIPPER_TRIES:  # command or ACK lost: again
        core._gripper_tries += 1
        core._gripper_sent = False
        return STOP
    if core._gripper_result is not None and core._gripper_result != mavlink.MAV_RESULT_ACCEPTED \
            and core._gripper_holding is grab:
        # refused, yet the gripper is already as this item wants it: the command ran before a restart
        core._event(f"item {mission.current + 1}: gripper already {'holding' if grab else 'empty'}: "
                    f"counted done (the robot's gripper state)", 3)
        core._gripper_result = mavlink.MAV_RESULT_ACCEPTED
    previous = items[mission.current - 1] if mission.current > 0 else None
    if (grab and core._gripper_result not in (None, mavlink.MAV_RESULT_ACCEPTED) and core._regrabs < REGRABS
            and previous is not None and previous.command == mavlink.MAV_CMD_NAV_WAYPOINT):
        core._regrabs += 1
        core._regrab_xy = (previous.x_m, previous.y_m)
        core._gripper_sent = False
        core._event(f"item {mission.current + 1}: grab failed; closing in on the pick point to try again", 3)
        return STOP
    if core._gripper_result != mavlink.MAV_RESULT_ACCEPTED:
        _gripper_failed(core, grab)
        return STOP
    core.carrying = grab
    _finish_item(core)
    return STOP


def _gripper_failed(core: AgentCore, grab: bool) -> None:
    """A gripper item that did not work is given up, never reported reached. A failed grab takes the
    drop that went with it along (the waypoint to the drop zone and the release): there is nothing to carry
    there. A failed release keeps the load and goes on (the twin judges the task)."""
    mission = core.vehicle.mission
    items = core._items()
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
    what = "failed" if core._gripper_result is not None else "gave no answer"
    core._say(mavlink.MAV_SEVERITY_ERROR, f"item {first + 1}: {'grab' if grab else 'release'} {what}; giving up "
              f"item{'s' if len(skipped) > 1 else ''} {', '.join(map(str, skipped))}")
    mission.give_up(skipped)
    core._set_mode(AgentMode.NAVIGATING, f"item {first + 1} given up")


def _finish_item(core: AgentCore) -> None:
    mission = core.vehicle.mission
    mission.item_reached(mission.current)
    core._set_mode(AgentMode.NAVIGATING, f"item {mission.current} done")


def returning(core: AgentCore, x: float, y: float, yaw: float) -> Command:
    """To the charger, queueing at it while it is taken (``ChargerQueue.approach``)."""
    left, right = core.queue.approach(x, y, yaw)
    return left, right, None


def docking(core: AgentCore, x: float, y: float, yaw: float) -> Command:
    """The fine approach onto the pad; backs out and tries again when it does not get there. A robot that
    crept off the pad while charging (``mode_redock``) settles on it again and charges on, unannounced."""
    pad = core._charger_xy(core._charger_in_use())
    if math.dist((x, y), pad) > DOCK_TOLERANCE_M:
        if core.now_s - core._phase_started_s > DOCK_GIVE_UP_S and not core.mode_redock:
            core._event("docking blocked: backing out to try again", 3)
            core._backoff_until_s = core.now_s + DOCK_BACKOFF_S
            core.nav.leg = None
            core._set_mode(AgentMode.RETURNING, "docking blocked")
            return STOP
        left, right = steer_to(x, y, yaw, *pad, speed_frac=0.3, slow_within_m=0.03)
        return left, right, None
    if core.mode_redock:
        core.mode_redock = False
        core._set_mode(AgentMode.CHARGING, "settled on the pad again", announce=False)
        return STOP
    core.counters.charges += 1
    core._set_mode(AgentMode.CHARGING, f"docked, charging to {core._charge_target:.0%}")
    return STOP


def charging(core: AgentCore, x: float, y: float, yaw: float) -> Command:
    """On the pad until the charge reaches the target; gives the pad up when the queue says so
    (``ChargerQueue.decision``), backs off when the pad does not charge."""
    index = core._charger_in_use()
    if math.dist((x, y), core._charger_xy(index)) > OFF_PAD_M:
        core.mode_redock = True
        core._set_mode(AgentMode.DOCKING, "crept off the pad centre: settling again", announce=False)
        return STOP
    charging_now = core.vehicle.state.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_CHARGING
    decision = core.queue.decision(index)
    if decision.action != pads.PadAction.KEEP:  # leave for work or to park, or swap and wait our turn
        core.queue.give_up(index, decision)
        return STOP
    soc = core.battery.soc_frac
    waited_s = core.now_s - core._phase_started_s
    if soc >= core._charge_target - 1e-3 or (not charging_now and waited_s > CHARGE_WAIT_S and soc > 0.98):
        core._done_charging()
    elif not charging_now and waited_s > CHARGE_WAIT_S * 3:
        core._say(mavlink.MAV_SEVERITY_WARNING, "not charging on the pad: backing off to wait")
        core.nav.leg = None
        core._set_mode(AgentMode.RETURNING, "pad busy")
    return STOP


def resuming(core: AgentCore, x: float, y: float, yaw: float) -> Command:
    """Back to the interrupted item: on to it as NAVIGATING (which plans the leg there)."""
    target = core._resume_item
    if target is None or target >= len(core._items()):
        core._set_mode(AgentMode.NAVIGATING, "resume")
    else:
        core._set_mode(AgentMode.NAVIGATING, f"resuming at item {target + 1}")
    return STOP


HANDLERS: dict[AgentMode, Handler] = {
    AgentMode.BOOT: hold_still,
    AgentMode.IDLE: hold_still,
    AgentMode.READY: ready,
    AgentMode.NAVIGATING: navigating,
    AgentMode.SERVICING: servicing,
    AgentMode.RETURNING: returning,
    AgentMode.DOCKING: docking,
    AgentMode.CHARGING: charging,
    AgentMode.RESUMING: resuming,
    AgentMode.FAILSAFE_HOLD: hold_still,
    AgentMode.DEPLETED: hold_still,
    AgentMode.BRIDGE_LOST: hold_still,
    AgentMode.PAUSED: paused,
}
assert set(HANDLERS) == set(AgentMode), "every AgentMode needs a handler"
