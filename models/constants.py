"""The e-puck's numbers, in one place.

Sources: the Webots e-puck guide and robot definition (numbers only), collected in
``shared/docs/REFERENCE.md``. Everything else in the project (the twin's body, the grid
inflation, the controllers, the energy model of the scheduler) reads them from here.

The power model is ours: the e-puck's documentation gives about 5 Wh and about 3 h of
use, i.e. about 1.7 W on average. We split that into electronics (always on), the two
stepper motors (draw grows with step rate, plus the mechanical power they deliver) and
the camera (while streaming). At full speed the model draws 0.9 + 2 x 0.3 + 0.2 = 1.7 W.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class EPuckConstants:
    """Geometry, limits, sensors and power model of one e-puck."""

    body_diameter_m: float = 0.071
    body_height_m: float = 0.050
    mass_kg: float = 0.16
    wheel_radius_m: float = 0.0205
    axle_length_m: float = 0.052  # distance between the wheels' contact points
    max_wheel_speed_radps: float = 6.28
    encoder_resolution_rad: float = 0.00628
    # IR proximity sensors ps0..ps7, angle from the heading, counter-clockwise positive
    # (ps0 is front right, numbering goes clockwise as on the real robot).
    ir_angles_deg: tuple[float, ...] = (-17.0, -49.0, -90.0, -150.0, 150.0, 90.0, 49.0, 17.0)
    ir_range_m: float = 0.07
    ir_height_m: float = 0.034  # above the floor
    ir_noise_std_m: float = 0.0015
    ir_raw_contact: int = 4095
    ir_raw_at_range: int = 67
    camera_width_px: int = 52
    camera_height_px: int = 39
    camera_max_px: int = 64  # the twin renders at most 64 x 64
    camera_fov_rad: float = 0.84  # horizontal
    camera_height_m: float = 0.036
    battery_capacity_wh: float = 5.0
    battery_voltage_full_v: float = 4.2
    battery_voltage_empty_v: float = 3.3
    electronics_power_w: float = 0.9
    motor_power_at_max_speed_w: float = 0.3  # per motor, grows linearly with |omega|
    motor_efficiency: float = 0.6  # mechanical power / electrical power
    camera_power_w: float = 0.2
    max_wheel_torque_nm: float = 0.02
    # Rolling resistance on the arena floor (dimensionless, assumed): the one value that the
    # scheduler's energy model and the grid envs' step energy both use. 0.01 is the value with
    # which the scheduler's analytic model matches the twin's measured driving energy within
    # 1 % (`ground calibrate-energy`); the grid envs used 0.02 before issue 13.
    rolling_resistance: float = 0.01
    gravity_mps2: float = 9.81

    @property
    def rolling_torque_nm(self) -> float:
        """Load torque [N m] on each wheel from rolling resistance: Crr m g r / 2."""
        return self.rolling_resistance * self.mass_kg * self.gravity_mps2 * self.wheel_radius_m / 2.0

    @property
    def body_radius_m(self) -> float:
        return self.body_diameter_m / 2.0

    @property
    def max_speed_mps(self) -> float:
        """Top linear speed [m/s]: wheel limit x wheel radius (about 0.129 m/s)."""
        return self.max_wheel_speed_radps * self.wheel_radius_m

    @property
    def max_yaw_rate_radps(self) -> float:
        """Top turn rate in place [rad/s]: 2 v_max / axle."""
        return 2.0 * self.max_speed_mps / self.axle_length_m

    @property
    def ir_angles_rad(self) -> tuple[float, ...]:
        return tuple(math.radians(a) for a in self.ir_angles_deg)

    @property
    def battery_capacity_j(self) -> float:
        return self.battery_capacity_wh * 3600.0

    def motor_electrical_power_w(self, omega_radps: float, torque_nm: float) -> float:
        """Electrical power [W] of one motor turning at ``omega`` against ``torque``."""
        step_power = self.motor_power_at_max_speed_w * min(
            abs(omega_radps) / self.max_wheel_speed_radps, 1.0
        )
        return step_power + abs(omega_radps * torque_nm) / self.motor_efficiency

    def ir_raw_from_distance(self, distance_m: float) -> int:
        """The real sensor's raw reading (4095 at contact, ~67 at 7 cm), exponential fit."""
        if distance_m >= self.ir_range_m:
            return 0
        ratio = self.ir_raw_at_range / self.ir_raw_contact
        return int(round(self.ir_raw_contact * ratio ** (max(distance_m, 0.0) / self.ir_range_m)))

    def voltage_from_soc(self, soc: float) -> float:
        """Open-circuit cell voltage [V] for a state of charge in [0, 1] (linear model)."""
        soc = min(max(soc, 0.0), 1.0)
        return self.battery_voltage_empty_v + soc * (
            self.battery_voltage_full_v - self.battery_voltage_empty_v
        )


EPUCK = EPuckConstants()
