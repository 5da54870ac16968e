"""Analytic 2-D ray casting and distances against a scenario's footprints (numpy, batched).

The multi-robot training env uses it for its IR-like ranges, robot-obstacle contacts and
the neighbours' bodies; the ViT dataset uses it for ground-truth labels (what lies in
each camera sector, how far). Everything is in the world plane (x east, y north) and is
exact: ray/circle by the quadratic, ray/rotated-box by the slab method, the arena's
walls as its four inner faces. A ray that starts inside a shape hits at distance 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.scenario import Scenario


@dataclass(frozen=True)
class Footprints:
    """Static shapes as arrays: circles (x, y, r) and boxes (x, y, half x, half y, yaw)."""

    width_m: float
    height_m: float
    circles: np.ndarray  # [C, 3]
    boxes: np.ndarray  # [B, 5]
    walls: bool = True  # the arena's walls count as obstacles

    @classmethod
    def from_scenario(cls, scenario: Scenario, extra_circles: list[tuple[float, float, float]] | None = None,
                      walls: bool = True) -> "Footprints":
        circles = [(o.x_m, o.y_m, o.radius_m) for o in scenario.obstacles if o.kind == "cylinder"]
        circles += list(extra_circles or [])
        boxes = [(o.x_m, o.y_m, o.size_x_m / 2, o.size_y_m / 2, math.radians(o.yaw_deg))
                 for o in scenario.obstacles if o.kind == "box"]
        return cls(scenario.arena.width_m, scenario.arena.height_m,
                   np.asarray(circles, dtype=np.float64).reshape(-1, 3), np.asarray(boxes, dtype=np.float64).reshape(-1, 5), walls)

    def distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance [m] from points to the nearest static footprint or wall (0 inside)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        best = np.full(x.shape, np.inf)
        if self.walls:
            best = np.minimum.reduce([best, x, self.width_m - x, y, self.height_m - y])
            best = np.maximum(best, 0.0)
        for cx, cy, r in self.circles:
            best = np.minimum(best, np.maximum(np.hypot(x - cx, y - cy) - r, 0.0))
        for cx, cy, hx, hy, yaw in self.boxes:
            c, s = math.cos(yaw), math.sin(yaw)
            dx, dy = x - cx, y - cy
            lx = np.abs(c * dx + s * dy) - hx
            ly = np.abs(-s * dx + c * dy) - hy
            best = np.minimum(best, np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0)))
        return best

    def cast(self, ox: np.ndarray, oy: np.ndarray, angle_rad: np.ndarray, max_range_m: float,
             circles: np.ndarray | None = None) -> np.ndarray:
        """Distance [m] along each ray to the first hit, ``inf`` beyond ``max_range_m``.

        ``ox``, ``oy``, ``angle_rad`` broadcast together; ``circles`` adds moving circles
        ``[..., M, 3]`` (x, y, r) that broadcast against the rays' shape + (M,) (e.g.
        the other robots' bodies); a row of NaN never hits (it leaves a slot out).
        """
        ox, oy, ang = np.broadcast_arrays(np.asarray(ox, float), np.asarray(oy, float), np.asarray(angle_rad, float))
        ux, uy = np.cos(ang), np.sin(ang)
        t = np.full(ox.shape, np.inf)
        if self.walls:
            with np.errstate(divide="ignore", invalid="ignore"):
                for dist_to_face, u in ((ox, -ux), (self.width_m - ox, ux), (oy, -uy), (self.height_m - oy, uy)):
                    hit = np.where(u > 1e-12, np.maximum(dist_to_face, 0.0) / u, np.inf)
                    t = np.minimum(t, hit)
        if len(self.circles):
            t = np.minimum(t, _ray_circles(ox, oy, ux, uy, self.circles).min(axis=-1))
        if circles is not None and np.size(circles):
            t = np.minimum(t, _ray_circles(ox, oy, ux, uy, np.asarray(circles, float)).min(axis=-1))
        for cx, cy, hx, hy, yaw in self.boxes:
            c, s = math.cos(yaw), math.sin(yaw)
            dx, dy = ox - cx, oy - cy
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            vx, vy = c * ux + s * uy, -s * ux + c * uy
            with np.errstate(divide="ignore", invalid="ignore"):
                t1x, t2x = (-hx - lx) / vx, (hx - lx) / vx
                t1y, t2y = (-hy - ly) / vy, (hy - ly) / vy
            # a ray parallel to a slab is inside it for all t or never
            inside_x = np.abs(lx) <= hx
            inside_y = np.abs(ly) <= hy
            par_x = np.abs(vx) < 1e-12
            par_y = np.abs(vy) < 1e-12
            tminx = np.where(par_x, np.where(inside_x, -np.inf, np.inf), np.minimum(t1x, t2x))
            tmaxx = np.where(par_x, np.where(inside_x, np.inf, -np.inf), np.maximum(t1x, t2x))
            tminy = np.where(par_y, np.where(inside_y, -np.inf, np.inf), np.minimum(t1y, t2y))
            tmaxy = np.where(par_y, np.where(inside_y, np.inf, -np.inf), np.maximum(t1y, t2y))
            tmin = np.maximum(tminx, tminy)
            tmax = np.minimum(tmaxx, tmaxy)
            hit = (tmax >= np.maximum(tmin, 0.0))
            t = np.minimum(t, np.where(hit, np.maximum(tmin, 0.0), np.inf))
        return np.where(t <= max_range_m, t, np.inf)


def _ray_circles(ox, oy, ux, uy, circles: np.ndarray) -> np.ndarray:
    """[..., M] hit distances of rays [...] against circles [M, 3] or [..., M, 3]; NaN rows never hit."""
    cx, cy, r = circles[..., 0], circles[..., 1], circles[..., 2]
    fx = ox[..., None] - cx
    fy = oy[..., None] - cy
    b = fx * ux[..., None] + fy * uy[..., None]
    cc = fx * fx + fy * fy - r * r
    disc = b * b - cc
    with np.errstate(invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        t = -b - root
        t = np.where(cc <= 0.0, 0.0, t)  # the origin is inside the circle
        ok = (disc >= 0.0) & ((t >= 0.0) | (cc <= 0.0)) & np.isfinite(cc)
    return np.where(ok, np.maximum(t, 0.0), np.inf)
