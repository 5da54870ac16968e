"""Differential-drive kinematics of the e-puck, shared by the twin's scripted driver and the agent."""

from __future__ import annotations

import math

from models.constants import EPUCK
from models.frames import wrap_angle


def wheel_speeds(v_mps: float, w_radps: float) -> tuple[float, float]:
    """Body speed [m/s] and turn rate [rad/s] to wheel speeds [rad/s], scaled into the motor limit."""
    r, half = EPUCK.wheel_radius_m, EPUCK.axle_length_m / 2
    left, right = (v_mps - w_radps * half) / r, (v_mps + w_radps * half) / r
    biggest = max(abs(left), abs(right))
    if biggest > EPUCK.max_wheel_speed_radps:
        scale = EPUCK.max_wheel_speed_radps / biggest
        left, right = left * scale, right * scale
    return left, right


def steer_to(x_m: float, y_m: float, yaw_rad: float, tx_m: float, ty_m: float, speed_frac: float = 0.85,
             slow_within_m: float = 0.05, turn_in_place_rad: float = 0.6) -> tuple[float, float]:
    """Turn-then-drive toward a target point: wheel speeds [rad/s] within the e-puck's limits.

    Turns in place while the heading error exceeds ``turn_in_place_rad``; otherwise drives at
    ``speed_frac`` of top speed scaled by cos(error), slowing within ``slow_within_m`` of the
    target, with a proportional heading correction.
    """
    error = wrap_angle(math.atan2(ty_m - y_m, tx_m - x_m) - yaw_rad)
    distance = math.hypot(tx_m - x_m, ty_m - y_m)
    if abs(error) > turn_in_place_rad:
        return wheel_speeds(0.0, math.copysign(min(3.0 * abs(error), EPUCK.max_yaw_rate_radps), error))
    v = speed_frac * EPUCK.max_speed_mps * math.cos(error) * min(1.0, distance / slow_within_m + 0.2)
    return wheel_speeds(v, 3.0 * error)
