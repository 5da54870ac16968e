"""The battery manager: will the charge last, and when to go and charge.

State of charge is read from the battery voltage the bridge reports (mV resolution, the
e-puck model's linear curve in ``models.constants``: about 20 J per mV on a 5 Wh cell),
which is much finer than the 1 % ``battery_remaining`` field.

Energy to finish = (the rest of the mission's path, along the static map's geodesic
distances, then on to the nearest charger) x energy per metre + the remaining service
times x idle power, times a margin. Energy per metre and idle power start from the
e-puck's power model at cruise speed; the margin is learnt from what the robot measures:
an exponential average of measured / predicted energy over each stretch of driving,
never below 1.2. The robot turns back to charge when the charge left after finishing
would fall below ``reserve_frac`` of capacity, i.e. *before* the reserve is crossed.

Charging aims at ``target_frac`` (default 0.8: stopping short of full spares a lithium
cell, as the paper's recharging module asks) and a top-up happens when a task ends next
to a free charger and the charge is below ``topup_below_frac``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.constants import EPUCK
from models.grid import OccupancyGrid

CRUISE_FRACTION = 0.85


@dataclass
class BatteryConfig:
    reserve_frac: float = 0.10
    target_frac: float = 0.80
    topup_below_frac: float = 0.50
    topup_within_m: float = 0.35
    margin_min: float = 1.2
    margin_max: float = 2.5  # crawling past people measures huge J/m; that is not what the next leg costs


class BatteryManager:
    def __init__(self, grid: OccupancyGrid, capacity_j: float, config: BatteryConfig | None = None) -> None:
        self.grid = grid
        self.capacity_j = capacity_j
        self.config = config or BatteryConfig()
        v = CRUISE_FRACTION * EPUCK.max_speed_mps
        drive_w = EPUCK.electronics_power_w + 2 * EPUCK.motor_power_at_max_speed_w * CRUISE_FRACTION
        self.energy_per_m_j = drive_w / v * 1.15  # turns and slow-downs on top of straight cruising
        self.idle_w = EPUCK.electronics_power_w + EPUCK.camera_power_w
        self.margin = self.config.margin_min
        self._fields: dict[tuple[int, int], np.ndarray] = {}
        self._metres = 0.0
        self._measured_j = 0.0
        self.soc_frac = math.nan

    def update(self, voltage_v: float) -> None:
        soc = (voltage_v - EPUCK.battery_voltage_empty_v) / (EPUCK.battery_voltage_full_v - EPUCK.battery_voltage_empty_v)
        if math.isfinite(soc):
            self.soc_frac = min(max(soc, 0.0), 1.0)

    @property
    def energy_j(self) -> float:
        return self.soc_frac * self.capacity_j

    def distance_m(self, a: tuple[float, float], b: tuple[float, float]) -> float:
        key = self.grid.cell_of(*b)
        field = self._fields.get(key)
        if field is None:
            field = self._fields[key] = self.grid.distance_field(b)
        d = float(field[self.grid.cell_of(*a)])
        return d if math.isfinite(d) else math.dist(a, b) * 3

    def needed_j(self, here: tuple[float, float], points: list[tuple[float, float]], service_s: float,
                 charger_xy: tuple[float, float]) -> float:
        """Energy [J] to visit ``points`` in order, serve ``service_s``, then reach the charger."""
        length = 0.0
        at = here
        for point in points:
            length += self.distance_m(at, point)
            at = point
        length += self.distance_m(at, charger_xy)
        drive_s = length / (CRUISE_FRACTION * EPUCK.max_speed_mps)
        return self.margin * (length * self.energy_per_m_j + (service_s + 0.2 * drive_s) * self.idle_w)

    def must_charge(self, needed_j: float) -> bool:
        return self.energy_j - needed_j < self.config.reserve_frac * self.capacity_j

    # -- learning the margin from measurements ------------------------------------------------

    def observe(self, metres: float, measured_j: float) -> None:
        """Book one tick of driving (not charging): metres driven and energy the voltage says went."""
        self._metres += metres
        self._measured_j += measured_j
        if self._metres >= 0.5:
            ratio = self._measured_j / (self._metres * self.energy_per_m_j)
            if math.isfinite(ratio) and ratio > 0:
                learnt = 0.7 * self.margin + 0.3 * 1.15 * ratio
                self.margin = min(max(self.config.margin_min, learnt), self.config.margin_max)
            self._metres = self._measured_j = 0.0
