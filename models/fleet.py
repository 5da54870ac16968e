"""Fleet-link conventions shared by the agents and the ground station.

Every agent is a MAVLink vehicle: system id = robot id (1..250), component
``MAV_COMP_ID_AUTOPILOT1``, ``MAV_TYPE_GROUND_ROVER``, MAVLink 2 only, signed by default.
The ground is system 255, component ``MAV_COMP_ID_MISSIONPLANNER``, on UDP 14550.

**The dialect is ArduPilot Rover's.** The heartbeat says ``MAV_AUTOPILOT_ARDUPILOTMEGA``
and ``custom_mode`` is a Rover mode number (``RoverMode``). Why Rover and not PX4: the
e-puck is a ground rover, and ArduPilot is the one stack whose rover modes are in every
stock GCS's tables (MAVProxy, Mission Planner, QGroundControl's APM plugin); MAVProxy
picks its table from ``autopilot`` and ``type``, so ``mode AUTO``, ``mode HOLD``, ``rtl``
and ``mode MANUAL`` work with no plugin. PX4's rover support is newer, its modes are
main/sub-mode pairs that only the PX4 plugins decode, and MAVProxy's PX4 table has no
HOLD. What follows from Rover's conventions:

- ``custom_mode``: MANUAL (idle: disarmed, or armed and doing nothing), HOLD (stopped
  with the mission kept: paused by the operator, the link-loss failsafe, a flat battery, no
  bridge), AUTO (running the mission), RTL (going back to its charger), DOCK (docking and
  charging), INITIALISING (boot). ``MAV_CMD_DO_SET_MODE`` (param1 = custom-mode flag,
  param2 = the mode) and the older ``SET_MODE`` message accept MANUAL, HOLD, AUTO, RTL
  (and SMART_RTL as RTL); ``MAV_CMD_DO_PAUSE_CONTINUE`` pauses (HOLD) and resumes (AUTO).
- Mission item 0 is home: an upload's item 0 is ignored and a download's item 0 is the
  robot's home (``HOME_POSITION``); the mission proper is items 1..n, as
  ``MISSION_CURRENT.seq`` and ``MISSION_ITEM_REACHED.seq`` count them, and
  ``MISSION_CURRENT.total`` = n. Inside a process items are numbered from 0 (item 1 on the
  wire is item 0 in ``agent.mission_service`` and in the ground's plans): ``WIRE_SEQ_OFFSET``.
- The agent's finer state (docking, charging, servicing, resuming, ...; ``AgentMode``)
  stays visible: it is sent as ``NAMED_VALUE_INT`` ``"AGENT_MODE"`` with every heartbeat and
  on every change, announced in a ``STATUSTEXT``, and ``MISSION_CURRENT.mission_state``
  says ACTIVE, PAUSED or COMPLETE. The project's ground station reads exactly these.
"""

from __future__ import annotations

import enum
from typing import cast

from pymavlink.dialects.v20 import common as mavlink

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER
AGENT_COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
DEFAULT_GCS_PORT = 14550
HEARTBEAT_PERIOD_S = 1.0


class AgentMode(enum.IntEnum):
    """``HEARTBEAT.custom_mode`` of an agent."""

    BOOT = 0
    IDLE = 1  # disarmed
    READY = 2  # armed, waiting for MISSION_START
    NAVIGATING = 3  # to the current mission item
    SERVICING = 4  # holding at a point, gripper
    RETURNING = 5  # to a charger
    DOCKING = 6
    CHARGING = 7
    RESUMING = 8  # back to the mission after charging or an avoidance
    FAILSAFE_HOLD = 9  # link loss or an emergency stop
    DEPLETED = 10  # battery flat: nothing moves
    BRIDGE_LOST = 11  # no tick from the robot (the twin or its driver) for a second: wheels unknown, mission kept
    PAUSED = 12  # stopped by the operator (mode HOLD, DO_PAUSE_CONTINUE): mission kept, AUTO resumes it

    @property
    def label(self) -> str:
        return self.name.lower().replace("_", " ")


class RoverMode(enum.IntEnum):
    """ArduPilot Rover's mode numbers (``HEARTBEAT.custom_mode``); those this vehicle uses."""

    MANUAL = 0
    HOLD = 4
    DOCK = 8
    AUTO = 10
    RTL = 11
    SMART_RTL = 12
    INITIALISING = 16


ROVER_MODE_OF = {
    AgentMode.BOOT: RoverMode.INITIALISING,
    AgentMode.IDLE: RoverMode.MANUAL,
    AgentMode.READY: RoverMode.MANUAL,
    AgentMode.NAVIGATING: RoverMode.AUTO,
    AgentMode.SERVICING: RoverMode.AUTO,
    AgentMode.RESUMING: RoverMode.AUTO,
    AgentMode.RETURNING: RoverMode.RTL,
    AgentMode.DOCKING: RoverMode.DOCK,
    AgentMode.CHARGING: RoverMode.DOCK,
    AgentMode.FAILSAFE_HOLD: RoverMode.HOLD,
    AgentMode.DEPLETED: RoverMode.HOLD,
    AgentMode.BRIDGE_LOST: RoverMode.HOLD,
    AgentMode.PAUSED: RoverMode.HOLD,
}
COMMANDABLE_ROVER_MODES = (RoverMode.MANUAL, RoverMode.HOLD, RoverMode.AUTO, RoverMode.RTL, RoverMode.SMART_RTL)
AGENT_MODE_VALUE_NAME = "AGENT_MODE"  # NAMED_VALUE_INT carrying the AgentMode
WIRE_SEQ_OFFSET = 1  # mission item k inside a process is item k + 1 on the wire (item 0 is home)
MISSION_MODES = {AgentMode.NAVIGATING, AgentMode.SERVICING, AgentMode.RETURNING, AgentMode.DOCKING,
                 AgentMode.CHARGING, AgentMode.RESUMING}


def rover_mode(mode: AgentMode) -> RoverMode:
    return ROVER_MODE_OF[mode]


def base_mode(armed: bool, mode: AgentMode) -> int:
    """``HEARTBEAT.base_mode`` as ArduPilot Rover sets it: custom mode on, armed flag, and the
    flags its mode table implies (AUTO and RTL are auto + guided + stabilize; HOLD guided + stabilize)."""
    flags: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    rover = rover_mode(mode)
    if rover == RoverMode.MANUAL:
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    else:
        flags |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if rover in (RoverMode.AUTO, RoverMode.RTL, RoverMode.SMART_RTL, RoverMode.DOCK):
        flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    elif rover == RoverMode.HOLD:
        flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    return flags


def system_status(mode: AgentMode) -> int:
    if mode == AgentMode.BOOT:
        return cast(int, mavlink.MAV_STATE_BOOT)
    if mode == AgentMode.DEPLETED:
        return cast(int, mavlink.MAV_STATE_EMERGENCY)
    if mode in (AgentMode.FAILSAFE_HOLD, AgentMode.BRIDGE_LOST):
        return cast(int, mavlink.MAV_STATE_CRITICAL)
    if mode in MISSION_MODES:
        return cast(int, mavlink.MAV_STATE_ACTIVE)
    return cast(int, mavlink.MAV_STATE_STANDBY)


# Telemetry the agent streams, with default rates [Hz]; the TELEM_*_HZ parameters, MAV_CMD_SET_MESSAGE_INTERVAL
# and REQUEST_DATA_STREAM change them (HOME_POSITION is sent when asked for and when home changes).
DEFAULT_STREAMS_HZ = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 4.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 4.0,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
}
