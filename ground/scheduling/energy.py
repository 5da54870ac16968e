"""The scheduler's energy and motion model: a handful of coefficients.

Energy drawn by a robot over a schedule is modelled as

    E = drive_j_per_m * metres driven + turn_j_per_rad * radians turned in place
        + idle_w * seconds elapsed (driving, turning, serving, waiting and charging alike)

i.e. ``idle_w`` is what the robot draws just being on (electronics and camera), and the
two motion coefficients are what the motors draw *on top of that*. Times follow from
``cruise_speed_mps`` and ``turn_rate_radps``. Charging on a pad adds
``charge_efficiency * pad power`` while the robot keeps drawing ``idle_w``.

``EnergyModel.from_constants()`` derives every coefficient analytically from
``models.constants.EPUCK`` (below); ``ground.scheduling.calibrate`` fits the same
coefficients by driving a robot in the pybullet twin, and ``EnergyModel.load`` reads the
JSON it writes.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from models.constants import EPUCK, EPuckConstants

from ground.scheduling.errors import SchedulingError

CRUISE_WHEEL_FRACTION = 0.8  # wheels at 80 % of the motor limit while driving or turning


@dataclass(frozen=True)
class EnergyModel:
    drive_j_per_m: float  # [J/m] motor energy per metre, on top of idle_w
    turn_j_per_rad: float  # [J/rad] motor energy per radian turned in place, on top of idle_w
    idle_w: float  # [W] drawn all the time the robot is on
    charge_efficiency: float  # battery gain / pad power while docked
    cruise_speed_mps: float  # [m/s] along paths
    turn_rate_radps: float  # [rad/s] turning in place
    source: str = "analytic"

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "source":
                continue
            if not value >= 0.0 or (f.name in ("cruise_speed_mps", "turn_rate_radps", "charge_efficiency") and value <= 0):
                raise SchedulingError(f"energy model: {f.name} must be positive, got {value}")

    @classmethod
    def from_constants(cls, c: EPuckConstants = EPUCK, camera_streaming: bool = True,
                       wheel_fraction: float = CRUISE_WHEEL_FRACTION) -> "EnergyModel":
        """Coefficients from the e-puck constants.

        Wheels turn at ``wheel_fraction`` of their limit, so each motor draws
        ``motor_power_at_max_speed_w * wheel_fraction`` plus the mechanical power against
        rolling resistance (``c.rolling_torque_nm``: Crr m g r / 2 per wheel) over its efficiency. Driving
        straight covers ``wheel_fraction * v_max`` metres per second; turning in place
        turns ``2 v / axle`` radians per second with the same motor draw. Idle is the
        electronics plus the camera (the agents stream it for obstacle detection). The
        twin's pad adds its full power (``charge_efficiency`` 1.0).
        """
        omega_radps = wheel_fraction * c.max_wheel_speed_radps
        speed_mps = omega_radps * c.wheel_radius_m
        motors_w = 2.0 * c.motor_electrical_power_w(omega_radps, c.rolling_torque_nm)
        turn_rate_radps = 2.0 * speed_mps / c.axle_length_m
        idle_w = c.electronics_power_w + (c.camera_power_w if camera_streaming else 0.0)
        return cls(
            drive_j_per_m=motors_w / speed_mps,
            turn_j_per_rad=motors_w / turn_rate_radps,
            idle_w=idle_w,
            charge_efficiency=1.0,
            cruise_speed_mps=speed_mps,
            turn_rate_radps=turn_rate_radps,
        )

    def net_charge_w(self, pad_power_w: float) -> float:
        """Battery gain [W] while docked on a pad of ``pad_power_w``."""
        return self.charge_efficiency * pad_power_w - self.idle_w

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "EnergyModel":
        try:
            data = json.loads(Path(path).read_text())
            return cls(**data)
        except (OSError, ValueError, TypeError) as error:
            raise SchedulingError(f"{path}: not an energy model file ({error})") from error
