"""Frames: the arena's world frame and MAVLink's local NED frame.

The world frame (scenario, pybullet) is ENU-like: x east, y north, z up, yaw counter-
clockwise from +x. MAVLink's ``MAV_FRAME_LOCAL_NED`` is x north, y east, z down, yaw
clockwise from north. Both share the arena's origin. Everything on the wire (bridge and
fleet link) is NED; everything inside a process is world frame. These functions are the
only place the two meet.
"""

from __future__ import annotations

import math


def world_to_ned(x_m: float, y_m: float, z_m: float = 0.0) -> tuple[float, float, float]:
    return (y_m, x_m, -z_m)


def ned_to_world(north_m: float, east_m: float, down_m: float = 0.0) -> tuple[float, float, float]:
    return (east_m, north_m, -down_m)


def yaw_world_to_ned(yaw_rad: float) -> float:
    """World yaw (CCW from east) to NED heading (CW from north), wrapped to (-pi, pi]."""
    return wrap_angle(math.pi / 2.0 - yaw_rad)


def yaw_ned_to_world(yaw_ned_rad: float) -> float:
    return wrap_angle(math.pi / 2.0 - yaw_ned_rad)


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    wrapped = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if wrapped <= 0.0:
        wrapped += 2.0 * math.pi
    return wrapped - math.pi


def yaw_to_quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about the frame's z axis."""
    return (math.cos(yaw_rad / 2.0), 0.0, 0.0, math.sin(yaw_rad / 2.0))


def quaternion_to_yaw(w: float, x: float, y: float, z: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
