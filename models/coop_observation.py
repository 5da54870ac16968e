"""The MADDPG actor's observation: own state, IR, neighbours, next waypoint (spec ``coop-local``).

The multi-robot training env (``twin/multirobot_env.py``) and the agent's local
controller both build the actor's input with ``build_coop_observation`` here, so the
numbers are identical in training and on the robot. The layout is an
``ObservationSpec`` (name, version, hash) recorded in the ONNX card; the runtime
(``models/onnx_actor.py``) refuses an actor trained on another layout.

Everything is egocentric (in the robot's body frame: x forward, y to the left), so one
actor serves any robot anywhere in any arena:

* ``own_velocity`` (2): forward speed / v_max, yaw rate / yaw-rate_max (the e-puck's
  limits from ``models.constants``), from the last wheel command;
* ``ir`` (8): ps0..ps7 ranges [m] from the rim as ``range / 0.07 m``, 1 where nothing is
  in range (the real sensor's 7 cm);
* ``waypoint`` (3): the next waypoint in the body frame, (x, y) / ``WAYPOINT_SCALE_M``
  clipped to [-1, 1], and its distance d as d / (d + ``WAYPOINT_SCALE_M``);
* ``neighbours`` (K x 5): the K nearest other robots (K = ``neighbours`` parameter,
  default 3), nearest first, each as (present flag, relative x, y in the body frame /
  ``NEIGHBOUR_SCALE_M`` clipped to [-1, 1], relative velocity x, y in the body frame /
  (2 v_max)); absent slots are all zeros. Only neighbours within ``NEIGHBOUR_RANGE_M``
  count (the ground relays positions fleet-wide; a limit keeps far robots out of the way).

Interpretation of the paper (000_*, sect. 4.2.1): it names MADDPG's decentralised
actors mu_i(O_i) but not what O_i holds; this layout (own state, IR, neighbours, next
waypoint) is the design card's.
"""

from __future__ import annotations

import numpy as np

from models.constants import EPUCK
from models.observation import ObservationError, ObservationField, ObservationSpec

WAYPOINT_SCALE_M = 0.5  # [m]
NEIGHBOUR_SCALE_M = 0.5  # [m]
NEIGHBOUR_RANGE_M = 0.6  # [m] neighbours farther than this are left out
NEIGHBOUR_FEATURES = 5


def coop_spec(neighbours: int = 3) -> ObservationSpec:
    if not 1 <= neighbours <= 8:
        raise ObservationError(f"coop-local: neighbours must be in 1..8, got {neighbours}")
    return ObservationSpec(
        "coop-local",
        1,
        (
            ObservationField("own_velocity", 2, "forward speed / v_max, yaw rate / yaw_rate_max (last command)"),
            ObservationField("ir", 8, "ps0..ps7 range / 0.07 m, 1 = nothing in range"),
            ObservationField("waypoint", 3, f"next waypoint body-frame x, y / {WAYPOINT_SCALE_M} m (clip 1), d / (d + {WAYPOINT_SCALE_M} m)"),
            ObservationField("neighbours", neighbours * NEIGHBOUR_FEATURES,
                             f"{neighbours} nearest robots within {NEIGHBOUR_RANGE_M} m: present, body-frame rel x, y / "
                             f"{NEIGHBOUR_SCALE_M} m (clip 1), rel vx, vy / (2 v_max); zeros when absent"),
        ),
        (("neighbours", neighbours), ("waypoint_scale_m", WAYPOINT_SCALE_M), ("neighbour_scale_m", NEIGHBOUR_SCALE_M),
         ("neighbour_range_m", NEIGHBOUR_RANGE_M), ("ir_range_m", EPUCK.ir_range_m),
         ("max_wheel_speed_radps", EPUCK.max_wheel_speed_radps), ("action", "wheel speeds left, right / max, in [-1, 1]")),
    )


COOP_V1 = coop_spec(3)


def _body(dx: np.ndarray, dy: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(yaw), np.sin(yaw)
    return c * dx + s * dy, -s * dx + c * dy


def build_coop_observation(spec: ObservationSpec, xy_m: np.ndarray, yaw_rad: np.ndarray, velocity_mps: np.ndarray,
                           v_fwd_mps: np.ndarray, yaw_rate_radps: np.ndarray, ir_m: np.ndarray, waypoint_xy_m: np.ndarray,
                           active: np.ndarray | None = None) -> np.ndarray:
    """Observations ``[N, spec.size]`` float32 of N robots seen together.

    ``xy_m`` [N, 2] positions, ``yaw_rad`` [N], ``velocity_mps`` [N, 2] world-frame
    velocities, ``v_fwd_mps`` and ``yaw_rate_radps`` [N] the robot's own motion, ``ir_m``
    [N, 8] IR ranges (``inf`` = nothing in range), ``waypoint_xy_m`` [N, 2]. ``active``
    [N] bool marks robots that others can see (default all). The agent calls this with
    its own row first and its neighbours' relayed states after it and keeps row 0.
    """
    if spec.name != "coop-local" or spec.version != 1:
        raise ObservationError(f"build_coop_observation builds coop-local v1, not {spec.name} v{spec.version}")
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    n = len(xy)
    yaw = np.asarray(yaw_rad, dtype=np.float64).reshape(n)
    vel = np.asarray(velocity_mps, dtype=np.float64).reshape(n, 2)
    ir = np.asarray(ir_m, dtype=np.float64).reshape(n, 8)
    wp = np.asarray(waypoint_xy_m, dtype=np.float64).reshape(n, 2)
    active = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool).reshape(n)
    k = int(spec.param("neighbours"))
    vmax = EPUCK.max_speed_mps
    out = np.zeros((n, spec.size), dtype=np.float32)
    out[:, spec.slice_of("own_velocity")] = np.stack(
        [np.asarray(v_fwd_mps, dtype=np.float64).reshape(n) / vmax,
         np.asarray(yaw_rate_radps, dtype=np.float64).reshape(n) / EPUCK.max_yaw_rate_radps], axis=1)
    out[:, spec.slice_of("ir")] = np.where(np.isfinite(ir), np.clip(ir / EPUCK.ir_range_m, 0.0, 1.0), 1.0)
    bx, by = _body(wp[:, 0] - xy[:, 0], wp[:, 1] - xy[:, 1], yaw)
    dist = np.hypot(bx, by)
    out[:, spec.slice_of("waypoint")] = np.stack(
        [np.clip(bx / WAYPOINT_SCALE_M, -1, 1), np.clip(by / WAYPOINT_SCALE_M, -1, 1), dist / (dist + WAYPOINT_SCALE_M)], axis=1)
    if n > 1:
        dx = xy[None, :, 0] - xy[:, None, 0]  # [i, j] = j relative to i
        dy = xy[None, :, 1] - xy[:, None, 1]
        d = np.hypot(dx, dy)
        visible = active[None, :] & (d <= NEIGHBOUR_RANGE_M) & ~np.eye(n, dtype=bool)
        d_sort = np.where(visible, d, np.inf)
        order = np.argsort(d_sort, axis=1, kind="stable")[:, : min(k, n - 1)]
        rows = np.arange(n)[:, None]
        present = np.isfinite(d_sort[rows, order])
        yaw_i = yaw[:, None]
        rx, ry = _body(dx[rows, order], dy[rows, order], yaw_i)
        rvx, rvy = _body(vel[order, 0] - vel[:, None, 0], vel[order, 1] - vel[:, None, 1], yaw_i)
        feats = np.stack([np.ones_like(rx), np.clip(rx / NEIGHBOUR_SCALE_M, -1, 1), np.clip(ry / NEIGHBOUR_SCALE_M, -1, 1),
                          rvx / (2 * vmax), rvy / (2 * vmax)], axis=2) * present[:, :, None]
        start = spec.slice_of("neighbours").start
        out[:, start:start + feats.shape[1] * NEIGHBOUR_FEATURES] = feats.reshape(n, -1)
    return out
