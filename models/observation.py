"""Observation builders for the grid planners, shared by the training env and the agent.

The twin's grid environments (``twin/gridenv.py``) and the agent's learned planner
(``models/learned_planner.py``) both call the functions here, so a model sees exactly
the same numbers in training and at run time. Every layout is a named
``ObservationSpec`` with a version and a hash; an ONNX card records the spec it was
trained on and the runtime refuses a model whose spec differs from the one it builds.

Two layouts:

``paper2-xy`` (the federated-DQN paper, 001_*): the robot's cell as (x, y). The paper
feeds whole-number coordinates; we scale them to [0, 1] by the grid's size (x = col /
(cols - 1), y = row / (rows - 1)). This is our interpretation; the information is the
same, and with the paper's preset it trained more reliably here (3 seeds: test success
1.0, 1.0, 1.0 scaled; 0.82, 1.0, 0.97 with raw whole numbers).

``egocentric-grid`` (the general PDQN planner, paper 000_* sect. 4.2): a square patch of
``2 r + 1`` cells centred on the robot, axis-aligned with the world (moves are world grid
moves, so rotating the patch with the heading would only make the job harder), in four
channels

* ``static_occupancy``: 1 on a cell blocked by the static (inflated) map or off the map;
* ``moving_now``: 1 on a cell covered by a moving obstacle now;
* ``moving_prev``: 1 on a cell covered by a moving obstacle one step earlier (a motion
  cue: with both frames the policy can tell where a person is heading);
* ``cost_to_go``: the static map's geodesic distance to the goal at each patch cell
  minus the distance at the robot's cell, in cells, divided by ``r * sqrt(2)`` and
  clipped to [-1.5, 1.5]; unreachable and off-map cells read ``+2``.

followed by goal features (unit vector to the goal, east and north; geodesic distance
squashed to [0, 1) as d / (d + 8 cells)) and the previous move as a one-hot (turns cost
energy, so the policy must know its heading). The cost-to-go patch is what lets a small
network generalise to maps it never saw: the best move is readable locally, the network
learns when to follow it and when a moving obstacle makes it wait or detour.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from models import grid_moves
from models.errors import ModelsError
from models.grid_moves import cost_to_go_m


class ObservationError(ModelsError):
    """An observation was asked for with inputs that do not fit its spec."""


# ----------------------------------------------------------------------------- the spec


@dataclass(frozen=True)
class ObservationField:
    name: str
    size: int
    description: str


@dataclass(frozen=True)
class ObservationSpec:
    """A named, versioned layout of a flat float32 observation vector."""

    name: str
    version: int
    fields: tuple[ObservationField, ...]
    params: tuple[tuple[str, object], ...] = field(default=())

    @property
    def size(self) -> int:
        return sum(f.size for f in self.fields)

    def param(self, key: str) -> Any:  # the value given to the spec: an int, float, str or list
        return dict(self.params)[key]

    def slice_of(self, name: str) -> slice:
        """Where field ``name`` lies in the vector."""
        start = 0
        for f in self.fields:
            if f.name == name:
                return slice(start, start + f.size)
            start += f.size
        raise ObservationError(f"spec {self.name} v{self.version} has no field {name!r}")

    def canonical(self) -> dict[str, Any]:
        """What the hash covers: name, version, field names and sizes, parameters."""
        return {
            "name": self.name,
            "version": self.version,
            "fields": [[f.name, f.size] for f in self.fields],
            "params": {k: v for k, v in self.params},
        }

    @property
    def hash(self) -> str:
        """First 16 hex digits of the SHA-256 of the canonical JSON layout."""
        text = json.dumps(self.canonical(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        out = self.canonical()
        out["hash"] = self.hash
        out["size"] = self.size
        out["descriptions"] = {f.name: f.description for f in self.fields}
        return out


PAPER2_MOVES = ("up", "down", "left", "right")  # up = north = +row, right = east = +col
PAPER2_DELTAS_RC = grid_moves.deltas(grid_moves.PAPER2_4)


def paper2_spec(rows: int = 10, cols: int = 10) -> ObservationSpec:
    return ObservationSpec(
        "paper2-xy",
        1,
        (
            ObservationField("x_frac", 1, "robot column / (cols - 1), east"),
            ObservationField("y_frac", 1, "robot row / (rows - 1), north"),
        ),
        (("rows", rows), ("cols", cols)),
    )


# General moves: 8 compass moves then "stay". Row grows north, column grows east.
MOVES_8 = ("N", "NE", "E", "SE", "S", "SW", "W", "NW", "stay")
DELTAS_8_RC = grid_moves.deltas(grid_moves.COMPASS_8, stay=True)
MOVES_4 = ("N", "E", "S", "W", "stay")
DELTAS_4_RC = grid_moves.deltas(grid_moves.COMPASS_4, stay=True)

UNREACHABLE_COST = 2.0  # cost_to_go value of unreachable and off-map cells
COST_CLIP = 1.5
GOAL_DISTANCE_HALF_CELLS = 8.0  # goal_distance = d / (d + this)


def egocentric_spec(patch_radius_cells: int = 3, moves: int = 8) -> ObservationSpec:
    if moves not in (4, 8):
        raise ObservationError(f"egocentric-grid: moves must be 4 or 8, got {moves}")
    if not 1 <= patch_radius_cells <= 10:
        raise ObservationError(f"egocentric-grid: patch_radius_cells must be in 1..10, got {patch_radius_cells}")
    side = 2 * patch_radius_cells + 1
    cells = side * side
    return ObservationSpec(
        "egocentric-grid",
        1,
        (
            ObservationField("static_occupancy", cells, f"{side}x{side} patch, row-major from south-west, 1 = blocked or off-map"),
            ObservationField("moving_now", cells, "1 = covered by a moving obstacle now"),
            ObservationField("moving_prev", cells, "1 = covered by a moving obstacle one step earlier"),
            ObservationField("cost_to_go", cells, "static geodesic cost-to-go minus the robot cell's, cells / (r sqrt 2), clip 1.5, unreachable 2"),
            ObservationField("goal_direction", 2, "unit vector robot -> goal (east, north)"),
            ObservationField("goal_distance", 1, "geodesic distance d [cells] as d / (d + 8)"),
            ObservationField("previous_move", moves + 1, "one-hot of the previous move (last = stay / start)"),
        ),
        (("patch_radius_cells", patch_radius_cells), ("moves", moves), ("cost", "static-geodesic-8")),
    )


def move_deltas(spec: ObservationSpec) -> np.ndarray:
    """The (d_row, d_col) of each action of a spec's action space."""
    if spec.name == "paper2-xy":
        return PAPER2_DELTAS_RC
    return DELTAS_8_RC if spec.param("moves") == 8 else DELTAS_4_RC


# ----------------------------------------------------------------------------- builders


def build_paper2(spec: ObservationSpec, robot_rc: np.ndarray) -> np.ndarray:
    """``paper2-xy`` observations, float32 ``[N, 2]``, for robot cells ``[N, 2]``."""
    rc = np.asarray(robot_rc, dtype=np.float64).reshape(-1, 2)
    rows, cols = int(spec.param("rows")), int(spec.param("cols"))
    out = np.empty((rc.shape[0], 2), dtype=np.float32)
    out[:, 0] = rc[:, 1] / max(cols - 1, 1)
    out[:, 1] = rc[:, 0] / max(rows - 1, 1)
    return out


def build_egocentric(
    spec: ObservationSpec,
    static_occupied: np.ndarray,
    cost_m: np.ndarray,
    cell_m: float | np.ndarray,
    robot_rc: np.ndarray,
    goal_rc: np.ndarray,
    moving_now: np.ndarray,
    moving_prev: np.ndarray,
    previous_move: np.ndarray,
) -> np.ndarray:
    """``egocentric-grid`` observations, float32 ``[N, spec.size]``.

    Arrays are batched over N robots (each on its own map of the same padded shape
    ``[N, H, W]``): ``static_occupied`` bool, ``cost_m`` the static cost-to-go [m] from
    ``cost_to_go_m``, ``moving_now``/``moving_prev`` bool, ``robot_rc``/``goal_rc`` int
    ``[N, 2]``, ``previous_move`` int ``[N]`` (index into the spec's moves; ``moves`` =
    stay, also used at the start).
    """
    if spec.name != "egocentric-grid":
        raise ObservationError(f"build_egocentric needs an egocentric-grid spec, got {spec.name}")
    occ = np.asarray(static_occupied, dtype=bool)
    if occ.ndim != 3:
        raise ObservationError(f"static_occupied must be [N, H, W], got shape {occ.shape}")
    n, h, w = occ.shape
    r = int(spec.param("patch_radius_cells"))
    moves = int(spec.param("moves"))
    offs = np.arange(-r, r + 1)
    robot = np.asarray(robot_rc, dtype=np.int64).reshape(n, 2)
    goal = np.asarray(goal_rc, dtype=np.int64).reshape(n, 2)
    rr = robot[:, 0, None, None] + offs[None, :, None]  # [N, side, 1], south to north
    cc = robot[:, 1, None, None] + offs[None, None, :]  # [N, 1, side], west to east
    inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    rrc = np.clip(rr, 0, h - 1)
    ccc = np.clip(cc, 0, w - 1)
    nn = np.arange(n)[:, None, None]

    static = np.where(inside, occ[nn, rrc, ccc], True)
    now = np.where(inside, np.asarray(moving_now, dtype=bool)[nn, rrc, ccc], False)
    prev = np.where(inside, np.asarray(moving_prev, dtype=bool)[nn, rrc, ccc], False)

    cell = np.broadcast_to(np.asarray(cell_m, dtype=np.float64), (n,))
    cost = np.asarray(cost_m, dtype=np.float64)
    here_m = cost[np.arange(n), robot[:, 0], robot[:, 1]]
    patch_m = np.where(inside, cost[nn, rrc, ccc], np.inf)
    scale = r * math.sqrt(2.0)
    with np.errstate(invalid="ignore"):
        rel = (patch_m - here_m[:, None, None]) / cell[:, None, None] / scale
    ctg = np.where(np.isfinite(rel), np.clip(rel, -COST_CLIP, COST_CLIP), UNREACHABLE_COST)

    d_east = (goal[:, 1] - robot[:, 1]).astype(np.float64)
    d_north = (goal[:, 0] - robot[:, 0]).astype(np.float64)
    norm = np.hypot(d_east, d_north)
    safe = np.where(norm > 0, norm, 1.0)
    here_cells = np.where(np.isfinite(here_m), here_m / cell, 1e6)

    onehot = np.zeros((n, moves + 1), dtype=np.float32)
    onehot[np.arange(n), np.asarray(previous_move, dtype=np.int64).reshape(n)] = 1.0

    out = np.concatenate(
        [
            static.reshape(n, -1).astype(np.float32),
            now.reshape(n, -1).astype(np.float32),
            prev.reshape(n, -1).astype(np.float32),
            ctg.reshape(n, -1).astype(np.float32),
            np.stack([d_east / safe, d_north / safe], axis=1).astype(np.float32),
            (here_cells / (here_cells + GOAL_DISTANCE_HALF_CELLS)).astype(np.float32)[:, None],
            onehot,
        ],
        axis=1,
    )
    return out


@dataclass
class EgocentricObserver:
    """One robot's ``egocentric-grid`` observer on one static map (the agent's path).

    Build it once per goal (it computes the cost-to-go field), then call ``observe``
    every decision with the robot's cell and the moving obstacles' cells.
    """

    spec: ObservationSpec
    static_occupied: np.ndarray  # bool [H, W]
    cell_m: float
    goal_rc: tuple[int, int]
    cost_m: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.static_occupied = np.asarray(self.static_occupied, dtype=bool)
        self.cost_m = cost_to_go_m(self.static_occupied, np.array(self.goal_rc), self.cell_m)

    def observe(
        self,
        robot_rc: tuple[int, int],
        moving_now: np.ndarray | None = None,
        moving_prev: np.ndarray | None = None,
        previous_move: int | None = None,
    ) -> np.ndarray:
        """The observation vector, float32 ``[spec.size]``."""
        shape = self.static_occupied.shape
        none = np.zeros(shape, dtype=bool)
        now = none if moving_now is None else np.asarray(moving_now, dtype=bool)
        prev = none if moving_prev is None else np.asarray(moving_prev, dtype=bool)
        stay = int(self.spec.param("moves"))
        obs = build_egocentric(
            self.spec,
            self.static_occupied[None],
            self.cost_m[None],
            self.cell_m,
            np.array([robot_rc]),
            np.array([self.goal_rc]),
            now[None],
            prev[None],
            np.array([stay if previous_move is None else previous_move]),
        )
        return cast(np.ndarray, obs[0])


PAPER2_V1 = paper2_spec()
EGOCENTRIC_V1 = egocentric_spec()

SPECS = {(s.name, s.version): s for s in (PAPER2_V1, EGOCENTRIC_V1)}
