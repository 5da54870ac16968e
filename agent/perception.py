"""What the robot senses beyond the static map: IR hits, camera detections and neighbours, as grid cells.

Every tick the eight IR ranges are turned into hit points in the world (from the robot's
pose and the sensors' angles); a hit farther than ``STATIC_MATCH_M`` from the static map's
obstacles is a *detection* (a person, a robot, clutter on the floor), and the cells within
``inflate_m`` of it are marked blocked with the time they were seen. Marks fade after
``fade_s`` without being seen again, so a person who walked away stops blocking the plan.
The camera detector (the shipped ViT, at the camera rate) adds an obstacle in each flagged
sector at the predicted distance, so a person is seen up to 0.5 m ahead, long before the
IR (7 cm) does. Neighbours relayed by the ground are marked the same way, every tick.

The emergency stop: any of the four front sensors (ps0, ps1, ps6, ps7) closer than
``stop_m`` to something stops the wheels until it clears.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from models.constants import EPUCK
from models.grid import OccupancyGrid

STATIC_MATCH_M = 0.012  # a hit this close to a known obstacle or wall is the static map
FRONT_SENSORS = (0, 1, 6, 7)


@dataclass
class Detection:
    x_m: float
    y_m: float
    time_s: float
    source: str  # "ir" or "neighbour" or "camera"


@dataclass
class ObstacleMemory:
    grid: OccupancyGrid
    obstacles: tuple  # the scenario's static obstacles
    arena_wh: tuple[float, float]
    fade_s: float = 3.0
    inflate_m: float = EPUCK.body_radius_m + 0.035
    stop_m: float = 0.012
    seen_s: np.ndarray = field(init=False)  # last time each cell was seen blocked (-inf never)
    detections: list[Detection] = field(default_factory=list)
    emergency: bool = False

    def __post_init__(self) -> None:
        self.seen_s = np.full(self.grid.shape, -np.inf)
        rows, cols = self.grid.shape
        self._cx = (np.arange(cols) + 0.5) * self.grid.cell_m
        self._cy = (np.arange(rows) + 0.5) * self.grid.cell_m

    def _is_static(self, x: float, y: float) -> bool:
        w, h = self.arena_wh
        if min(x, y, w - x, h - y) < STATIC_MATCH_M:
            return True
        return any(float(o.distance_to(x, y)) < STATIC_MATCH_M for o in self.obstacles)

    def _mark(self, x: float, y: float, now_s: float, radius_m: float) -> None:
        cell = self.grid.cell_m
        span = int(math.ceil(radius_m / cell)) + 1
        r0, c0 = self.grid.cell_of(x, y)
        rows, cols = self.grid.shape
        rs = slice(max(0, r0 - span), min(rows, r0 + span + 1))
        cs = slice(max(0, c0 - span), min(cols, c0 + span + 1))
        dx = self._cx[cs][None, :] - x
        dy = self._cy[rs][:, None] - y
        near = dx * dx + dy * dy <= radius_m * radius_m
        block = self.seen_s[rs, cs]
        block[near] = now_s

    def sense_ir(self, x_m: float, y_m: float, yaw_rad: float, ir_m, now_s: float) -> list[Detection]:
        """Add this tick's IR hits; return the new detections (not static map)."""
        found = []
        for index, (angle, distance) in enumerate(zip(EPUCK.ir_angles_rad, ir_m)):
            if not math.isfinite(distance):
                continue
            reach = EPUCK.body_radius_m + distance
            hx, hy = x_m + reach * math.cos(yaw_rad + angle), y_m + reach * math.sin(yaw_rad + angle)
            if self._is_static(hx, hy):
                continue
            self._mark(hx, hy, now_s, self.inflate_m)
            found.append(Detection(hx, hy, now_s, "ir"))
        self.emergency = any(math.isfinite(ir_m[i]) and ir_m[i] < self.stop_m for i in FRONT_SENSORS)
        self.detections = (self.detections + found)[-200:]
        return found

    def sense_camera(self, x_m: float, y_m: float, yaw_rad: float, detection, now_s: float) -> list[Detection]:
        """Add the camera detector's obstacles (sectors flagged within 0.5 m, at the predicted distance bin).

        Camera ranges are coarse (10-20 cm bins), so a detection within a bin's half width of
        a known obstacle or wall is taken for the static map and dropped.
        """
        low, high = detection.nearest_range_m
        if not detection.any or not math.isfinite(high):
            return []
        distance = (low + high) / 2
        tolerance = (high - low) / 2 + 0.03
        half_fov = EPUCK.camera_fov_rad / 2
        found = []
        for flagged, offset in zip(detection.sectors, (half_fov * 2 / 3, 0.0, -half_fov * 2 / 3)):  # left, centre, right
            if not flagged:
                continue
            reach = EPUCK.body_radius_m + distance
            hx, hy = x_m + reach * math.cos(yaw_rad + offset), y_m + reach * math.sin(yaw_rad + offset)
            w, h = self.arena_wh
            if min(hx, hy, w - hx, h - hy) < tolerance or any(float(o.distance_to(hx, hy)) < tolerance for o in self.obstacles):
                continue
            self._mark(hx, hy, now_s, self.inflate_m)
            found.append(Detection(hx, hy, now_s, "camera"))
        self.detections = (self.detections + found)[-200:]
        return found

    def sense_neighbour(self, x_m: float, y_m: float, now_s: float) -> None:
        self._mark(x_m, y_m, now_s, EPUCK.body_radius_m * 2 + 0.01)  # a lane 2 cells (0.1 m) aside stays open

    def blocked(self, now_s: float, clear_around: tuple[float, float] | None = None) -> np.ndarray:
        """Cells blocked by recent detections (bool [rows, cols]); the robot's own cell is never blocked."""
        mask = (now_s - self.seen_s) <= self.fade_s
        if clear_around is not None:
            r, c = self.grid.cell_of(*clear_around)
            mask[r, c] = False
        return mask
