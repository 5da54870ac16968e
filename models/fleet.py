"""Fleet-link conventions shared by the agents and the ground station.

Every agent is a MAVLink vehicle: system id = robot id (1..250), component
``MAV_COMP_ID_AUTOPILOT1``, ``MAV_TYPE_GROUND_ROVER``, MAVLink 2 only, signed by default.
The ground is system 255, component ``MAV_COMP_ID_MISSIONPLANNER``, on UDP 14550.

The agent's state travels in ``HEARTBEAT.custom_mode`` (numbers below, stable: a GCS may
rely on them) with ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` always set in ``base_mode``,
``MAV_MODE_FLAG_SAFETY_ARMED`` while armed and ``MAV_MODE_FLAG_AUTO_ENABLED`` while it
runs a mission. ``MAV_CMD_DO_SET_MODE`` takes ``param1`` = base mode (custom flag set),
``param2`` = one of the commandable custom modes.
"""

from __future__ import annotations

import enum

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

    @property
    def label(self) -> str:
        return self.name.lower().replace("_", " ")


COMMANDABLE_MODES = {AgentMode.IDLE, AgentMode.READY, AgentMode.NAVIGATING, AgentMode.RETURNING, AgentMode.FAILSAFE_HOLD}
MISSION_MODES = {AgentMode.NAVIGATING, AgentMode.SERVICING, AgentMode.RETURNING, AgentMode.DOCKING,
                 AgentMode.CHARGING, AgentMode.RESUMING}


def base_mode(armed: bool, mode: AgentMode) -> int:
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if mode in MISSION_MODES:
        flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    return flags


def system_status(mode: AgentMode) -> int:
    if mode == AgentMode.BOOT:
        return mavlink.MAV_STATE_BOOT
    if mode == AgentMode.DEPLETED:
        return mavlink.MAV_STATE_EMERGENCY
    if mode in (AgentMode.FAILSAFE_HOLD, AgentMode.BRIDGE_LOST):
        return mavlink.MAV_STATE_CRITICAL
    if mode in MISSION_MODES:
        return mavlink.MAV_STATE_ACTIVE
    return mavlink.MAV_STATE_STANDBY


# Telemetry the agent streams, with default rates [Hz]; MAV_CMD_SET_MESSAGE_INTERVAL changes them.
DEFAULT_STREAMS_HZ = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 4.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 4.0,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}
