"""Fast grid navigation environments for training the planners (numpy, many envs per step).

Two modes, one vectorised core (``GridVecEnv``) and a single-env Gymnasium wrapper
(``GridNavEnv``) that passes ``gymnasium.utils.env_checker.check_env``:

``paper2`` -- the federated-DQN paper (seed 001_*): the ``greenhouse`` scenario's grid
(10 x 10 cells of 0.12 m), state (x, y) of the robot's cell, four actions (up, down,
left, right), goal = the charging point. The paper's reward equation (its eq. 1) did not
survive in our copy; the text says the reward depends on the action performed and its
outcome. We use four outcomes: reaching the charger +1 (episode ends), hitting a plant or
a wall -1 (episode ends, the robot stays), a move that brings the robot closer to the
charger +0.1, one that takes it farther -0.1 ("closer" in Manhattan cells, which the
robot knows from its own (x, y) and the charger's, without a map). Episodes are cut
after 100 moves.
Starts are drawn uniformly among the free cells (the paper: "the initial state could be
any random location"), optionally restricted to one half of the greenhouse for a
federated client.

``general`` -- the PDQN planner (seed 000_* sect. 4.2): any map (procedurally generated
grids or scenarios' occupancy grids), moving obstacles, 8 moves + stay, observation
``egocentric-grid`` from ``models.observation``. Reward per step:

* progress: +0.1 per cell of static geodesic distance gained (a potential-based shaping
  on the distance field, so it does not change which path is best);
* time: -0.02 per "tick", the time a straight one-cell move takes at top speed;
* energy: -0.03 per tick-energy (the energy of a straight one-cell move), from the
  e-puck power model in ``models.constants`` -- electronics 0.9 W and camera 0.2 W all
  the time, each motor 0.3 W x |omega|/omega_max plus mechanical power / efficiency
  against a rolling load; a move costs its drive time, a change of heading costs the
  in-place turn (both wheels at top speed, opposite), a "stay" costs one tick of
  electronics and camera: turns and stops cost energy, as in the twin;
* collision: -1 and the episode ends (a static cell, a cut corner, or a cell covered by
  a moving obstacle); goal: +1 and the episode ends.

Moving obstacles ("movers", people in the twin) occupy a square footprint of radius 0 or
1 cells, walk straight with some persistence, turn at random, and move on a step with
probability ``p_move`` (0.25-0.75: people walk at 3-8 cm/s, the e-puck at 12.9 cm/s).
They never step onto the robot's cell: the grid model assumes people yield to a robot in
their way (in the twin they are kinematic and would push through); the robot must not
step into them. The robot moves first, then the movers.

Off-map cells are blocked. Maps of different sizes share one padded array ``[N, H, W]``;
padding is blocked and unreachable, exactly what the observation builder shows for
off-map cells, so a padded map and the bare map give identical observations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from models import grid_moves
from models.constants import EPUCK
from twin.errors import TwinError
from models.observation import (
    EGOCENTRIC_V1,
    ObservationSpec,
    build_egocentric,
    build_paper2,
    cost_to_go_m,
    move_deltas,
    paper2_spec,
)
from models.scenario import Scenario, load_scenario


class GridEnvError(TwinError):
    """A grid environment was configured with values it cannot use."""


# ----------------------------------------------------------------------------- energy

ROLLING_RESISTANCE = 0.02  # rolling resistance coefficient of the e-puck's wheels (our assumption)
BASE_POWER_W = EPUCK.electronics_power_w + EPUCK.camera_power_w  # always on


def _drive_power_w() -> float:
    """Electrical power [W] with both wheels at top speed against the rolling load."""
    load_nm = ROLLING_RESISTANCE * EPUCK.mass_kg * 9.81 * EPUCK.wheel_radius_m / 2.0
    motor = EPUCK.motor_electrical_power_w(EPUCK.max_wheel_speed_radps, load_nm)
    return BASE_POWER_W + 2.0 * motor


DRIVE_POWER_W = _drive_power_w()


def step_time_energy(length_cells: np.ndarray, turn_rad: np.ndarray, cell_m: np.ndarray, stay: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Duration [s] and energy [J] of grid steps: turn in place, then drive (or wait one tick)."""
    tick_s = cell_m / EPUCK.max_speed_mps
    drive_s = length_cells * cell_m / EPUCK.max_speed_mps
    turn_s = np.abs(turn_rad) / EPUCK.max_yaw_rate_radps
    time_s = np.where(stay, tick_s, drive_s + turn_s)
    energy_j = np.where(stay, BASE_POWER_W * tick_s, DRIVE_POWER_W * (drive_s + turn_s))
    return time_s, energy_j


@dataclass(frozen=True)
class GeneralReward:
    """Weights of the general mode's reward (see the module docstring)."""

    goal: float = 1.0
    collision: float = -1.0
    progress_per_cell: float = 0.1
    time_per_tick: float = -0.02
    energy_per_tick_energy: float = -0.03


@dataclass(frozen=True)
class Paper2Reward:
    goal: float = 1.0
    collision: float = -1.0
    closer: float = 0.1
    farther: float = -0.1
    collision_ends: bool = True  # False: the robot stays where it was and the episode goes on


# ----------------------------------------------------------------------------- episodes


@dataclass
class Episode:
    """One episode's map, start, goal and movers (cells are (row, col), row = north)."""

    occupied: np.ndarray  # bool [rows, cols], True = blocked
    cell_m: float
    start_rc: tuple[int, int]
    goal_rc: tuple[int, int]
    max_steps: int
    movers_rc: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    movers_radius: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    movers_p: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cost_m: np.ndarray | None = None  # static cost-to-go, filled by the env
    source: str = ""


def random_grid(rng: np.random.Generator, rows: int, cols: int, density: float) -> np.ndarray:
    """A random blocked/free grid: wall segments, blocks and blobs up to ``density``."""
    occ = np.zeros((rows, cols), dtype=bool)
    target = density * rows * cols
    for _ in range(200):
        if occ.sum() >= target:
            break
        kind = rng.random()
        if kind < 0.45:  # a wall segment, 1 cell thick
            length = int(rng.integers(3, max(4, max(rows, cols) // 2 + 1)))
            r, c = int(rng.integers(0, rows)), int(rng.integers(0, cols))
            if rng.random() < 0.5:
                occ[r, c:c + length] = True
            else:
                occ[r:r + length, c] = True
        elif kind < 0.8:  # a block
            h, w = int(rng.integers(1, 5)), int(rng.integers(1, 5))
            r, c = int(rng.integers(0, rows)), int(rng.integers(0, cols))
            occ[r:r + h, c:c + w] = True
        else:  # a round blob (inflated post)
            radius = float(rng.uniform(0.8, 2.6))
            r0, c0 = rng.uniform(0, rows), rng.uniform(0, cols)
            rr, cc = np.mgrid[0:rows, 0:cols]
            occ |= np.hypot(rr + 0.5 - r0, cc + 0.5 - c0) < radius
    return occ


def grid_document(episode: Episode, name: str = "generated-grid") -> dict:
    """The episode's map as a scenario document (one box per blocked cell).

    With ``cell_m`` >= 0.09 m a cell-sized box inflates only its own cell, so
    ``load_document(grid_document(e)).grid.occupied`` equals ``e.occupied``: the
    procedural training maps are representable as scenarios.
    """
    rows, cols = episode.occupied.shape
    cell = episode.cell_m
    obstacles = [
        {"id": f"cell-{r}-{c}", "kind": "box", "x_m": (c + 0.5) * cell, "y_m": (r + 0.5) * cell,
         "size_x_m": cell, "size_y_m": cell, "height_m": 0.1}
        for r, c in zip(*np.nonzero(episode.occupied))
    ]
    sx, sy = (episode.start_rc[1] + 0.5) * cell, (episode.start_rc[0] + 0.5) * cell
    gx, gy = (episode.goal_rc[1] + 0.5) * cell, (episode.goal_rc[0] + 0.5) * cell
    return {
        "name": name,
        "arena": {"width_m": cols * cell, "height_m": rows * cell},
        "grid": {"cell_m": cell},
        "obstacles": obstacles,
        "chargers": [{"id": "goal", "pose": {"x_m": gx, "y_m": gy}, "power_w": 2.5}],
        "robots": [{"id": 1, "start": {"x_m": sx, "y_m": sy}, "home_charger": "goal"}],
    }


def _pick_start_goal(rng: np.random.Generator, occ: np.ndarray, cell_m: float, min_cells: float
                     ) -> tuple[tuple[int, int], tuple[int, int], np.ndarray] | None:
    free = np.argwhere(~occ)
    if len(free) < 2:
        return None
    goal = tuple(int(v) for v in free[rng.integers(len(free))])
    cost = cost_to_go_m(occ, np.array(goal), cell_m)
    ok = np.argwhere(np.isfinite(cost) & (cost >= min_cells * cell_m))
    if len(ok) == 0:
        return None
    start = tuple(int(v) for v in ok[rng.integers(len(ok))])
    return start, goal, cost  # type: ignore[return-value]


def _place_movers(rng: np.random.Generator, occ: np.ndarray, start: tuple[int, int], count: int,
                  radius_choices: Sequence[int], p_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows, cols = occ.shape
    rcs, radii, ps = [], [], []
    for _ in range(count):
        for _try in range(30):
            radius = int(rng.choice(radius_choices))
            r, c = int(rng.integers(radius, max(radius + 1, rows - radius))), int(rng.integers(radius, max(radius + 1, cols - radius)))
            block = occ[max(r - radius, 0):r + radius + 1, max(c - radius, 0):c + radius + 1]
            near_start = max(abs(r - start[0]), abs(c - start[1])) <= radius + 1
            if block.size == (2 * radius + 1) ** 2 and not block.any() and not near_start:
                rcs.append((r, c))
                radii.append(radius)
                ps.append(float(rng.uniform(*p_range)))
                break
    return (np.array(rcs, dtype=np.int64).reshape(-1, 2), np.array(radii, dtype=np.int64), np.array(ps))


@dataclass
class ProceduralMaps:
    """Endless seeded procedural episodes for the general mode."""

    rows: tuple[int, int] = (10, 24)
    cols: tuple[int, int] = (10, 24)
    density: tuple[float, float] = (0.05, 0.35)
    movers: tuple[int, int] = (0, 4)  # inclusive range of the number of movers
    mover_radius: tuple[int, ...] = (0, 1)
    mover_p: tuple[float, float] = (0.25, 0.75)
    cell_m: float = 0.12
    min_start_goal_cells: float = 3.0
    max_steps_factor: float = 3.0  # max steps = factor x shortest path in cells + 20

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows[1], self.cols[1])

    def draw(self, rng: np.random.Generator) -> Episode:
        for _ in range(100):
            rows = int(rng.integers(self.rows[0], self.rows[1] + 1))
            cols = int(rng.integers(self.cols[0], self.cols[1] + 1))
            occ = random_grid(rng, rows, cols, float(rng.uniform(*self.density)))
            picked = _pick_start_goal(rng, occ, self.cell_m, self.min_start_goal_cells)
            if picked is None:
                continue
            start, goal, cost = picked
            count = int(rng.integers(self.movers[0], self.movers[1] + 1))
            movers = _place_movers(rng, occ, start, count, self.mover_radius, self.mover_p)
            steps = int(self.max_steps_factor * cost[start] / self.cell_m) + 20
            return Episode(occ, self.cell_m, start, goal, steps, *movers, cost_m=cost, source="procedural")
        raise GridEnvError("procedural map generator found no valid map in 100 draws; lower the density")


def scenario_episodes(scenarios: Sequence[str | Scenario], rng: np.random.Generator, per_scenario: int = 1,
                      movers: int = 0, mover_radius: Sequence[int] = (1,), mover_p: tuple[float, float] = (0.25, 0.75),
                      max_steps_factor: float = 3.0) -> list[Episode]:
    """Episodes on scenarios' occupancy grids: start at a robot's start, goal at a charger or task."""
    out = []
    for spec in scenarios:
        scenario = spec if isinstance(spec, Scenario) else load_scenario(spec)
        grid = scenario.grid
        goals = [c.pose.xy for c in scenario.chargers] + [(t.x_m, t.y_m) for t in scenario.tasks]
        for _ in range(per_scenario):
            robot = scenario.robots[int(rng.integers(len(scenario.robots)))]
            start = grid.cell_of(*robot.start.xy)
            options = [grid.cell_of(*g) for g in goals if grid.cell_of(*g) != start]
            goal = options[int(rng.integers(len(options)))]
            cost = cost_to_go_m(grid.occupied, np.array(goal), grid.cell_m)
            if not math.isfinite(cost[start]):
                raise GridEnvError(f"{scenario.source}: goal {goal} unreachable from robot {robot.id}'s start {start}")
            m = _place_movers(rng, grid.occupied, start, movers, mover_radius, mover_p)
            steps = int(max_steps_factor * cost[start] / grid.cell_m) + 20
            out.append(Episode(grid.occupied.copy(), grid.cell_m, start, goal, steps, *m, cost_m=cost, source=scenario.source))
    return out


def paper2_episodes(scenario: Scenario, region: str = "all", max_steps: int = 100) -> list[Episode]:
    """One episode per free start cell of ``region`` (all / west / east half) of the scenario."""
    grid = scenario.grid
    goal = grid.cell_of(*scenario.chargers[0].pose.xy)
    cost = cost_to_go_m(grid.occupied, np.array(goal), grid.cell_m)
    rows, cols = grid.shape
    out = []
    for r, c in np.argwhere(~grid.occupied):
        if (r, c) == goal or not math.isfinite(cost[r, c]):
            continue
        if region == "west" and c >= cols // 2 or region == "east" and c < cols // 2:
            continue
        out.append(Episode(grid.occupied, grid.cell_m, (int(r), int(c)), goal, max_steps, cost_m=cost, source=scenario.source))
    if not out:
        raise GridEnvError(f"{scenario.source}: no free start cell in region {region!r}")
    return out


# ----------------------------------------------------------------------------- the vector env

_FOOT = np.array([(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)], dtype=np.int64)
_MOVER_DIRS = grid_moves.deltas(grid_moves.COMPASS_8)  # a mover's heading index -> (d_row, d_col)
MAX_MOVERS = 6


class GridVecEnv(VectorEnv):
    """``num_envs`` grid navigation episodes stepped together in numpy.

    Episodes come from ``procedural`` (a ``ProceduralMaps``, drawn from the env's seeded
    generator) or from a fixed list ``episodes`` (env i plays episodes i, i + N, ... in
    turn; with ``cycle=False`` an env whose list is exhausted replays its last one).
    Autoreset is Gymnasium's SAME_STEP mode: a finished env's last observation is in
    ``info["final_obs"]`` and the returned observation is the next episode's first.
    ``info["is_success"]`` marks episodes that reached the goal.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, mode: str = "general", *, procedural: ProceduralMaps | None = None,
                 episodes: Sequence[Episode] | None = None, spec: ObservationSpec | None = None,
                 general_reward: GeneralReward = GeneralReward(), paper2_reward: Paper2Reward = Paper2Reward(),
                 seed: int | None = None) -> None:
        if mode not in ("general", "paper2"):
            raise GridEnvError(f"mode must be 'general' or 'paper2', got {mode!r}")
        if num_envs < 1:
            raise GridEnvError(f"num_envs must be >= 1, got {num_envs}")
        if (procedural is None) == (episodes is None or len(episodes) == 0):
            raise GridEnvError("give exactly one episode source: procedural=ProceduralMaps(...) or a non-empty episodes list")
        self.num_envs = num_envs
        self.mode = mode
        self.procedural = procedural
        self.episodes = list(episodes) if episodes else None
        self.general_reward = general_reward
        self.paper2_reward = paper2_reward
        if self.episodes:
            h = max(e.occupied.shape[0] for e in self.episodes)
            w = max(e.occupied.shape[1] for e in self.episodes)
        else:
            h, w = procedural.shape  # type: ignore[union-attr]
        self.shape = (h, w)
        if mode == "paper2":
            self.spec = spec or paper2_spec(h, w)
        else:
            self.spec = spec or EGOCENTRIC_V1
        self.deltas = move_deltas(self.spec)
        self.n_actions = len(self.deltas)
        self.stay_action = self.n_actions - 1 if mode == "general" else -1
        low, high = (0.0, 1.0) if mode == "paper2" else (-1.5, 2.0)
        self.single_observation_space = spaces.Box(low, high, (self.spec.size,), np.float32)
        self.single_action_space = spaces.Discrete(self.n_actions)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._rng = np.random.default_rng(seed)
        self._cursor = np.arange(num_envs) - num_envs
        self._alloc()

    # -- state ----------------------------------------------------------------------------

    def _alloc(self) -> None:
        n, (h, w) = self.num_envs, self.shape
        self.occ = np.ones((n, h, w), dtype=bool)
        self.cost = np.full((n, h, w), np.inf)
        self.cell_m = np.ones(n)
        self.robot = np.zeros((n, 2), dtype=np.int64)
        self.goal = np.zeros((n, 2), dtype=np.int64)
        self.heading = np.zeros(n)
        self.prev_move = np.full(n, max(self.stay_action, 0), dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        self.max_steps = np.zeros(n, dtype=np.int64)
        self.m_rc = np.zeros((n, MAX_MOVERS, 2), dtype=np.int64)
        self.m_on = np.zeros((n, MAX_MOVERS), dtype=bool)
        self.m_radius = np.zeros((n, MAX_MOVERS), dtype=np.int64)
        self.m_p = np.zeros((n, MAX_MOVERS))
        self.m_dir = np.zeros((n, MAX_MOVERS), dtype=np.int64)
        self.now = np.zeros((n, h, w), dtype=bool)
        self.prev = np.zeros((n, h, w), dtype=bool)
        self.path_m = np.zeros(n)
        self.energy_j = np.zeros(n)
        self.current: list[Episode | None] = [None] * n

    def _next_episode(self, i: int) -> Episode:
        if self.procedural is not None:
            return self.procedural.draw(self._rng)
        assert self.episodes is not None
        self._cursor[i] += self.num_envs
        k = min(int(self._cursor[i]), len(self.episodes) - 1) if not self.cycle else int(self._cursor[i]) % len(self.episodes)
        return self.episodes[k]

    cycle = True

    def _load(self, i: int, ep: Episode) -> None:
        rows, cols = ep.occupied.shape
        self.occ[i] = True
        self.occ[i, :rows, :cols] = ep.occupied
        if ep.cost_m is None:
            ep.cost_m = cost_to_go_m(ep.occupied, np.array(ep.goal_rc), ep.cell_m)
        self.cost[i] = np.inf
        self.cost[i, :rows, :cols] = ep.cost_m
        self.cell_m[i] = ep.cell_m
        self.robot[i] = ep.start_rc
        self.goal[i] = ep.goal_rc
        self.heading[i] = 0.0
        self.prev_move[i] = max(self.stay_action, 0)
        self.steps[i] = 0
        self.max_steps[i] = ep.max_steps
        k = min(len(ep.movers_rc), MAX_MOVERS)
        self.m_on[i] = False
        self.m_on[i, :k] = True
        self.m_rc[i, :k] = ep.movers_rc[:k]
        self.m_radius[i, :k] = ep.movers_radius[:k]
        self.m_p[i, :k] = ep.movers_p[:k]
        self.m_dir[i, :k] = self._rng.integers(0, 8, k)
        self.path_m[i] = 0.0
        self.energy_j[i] = 0.0
        self.current[i] = ep
        self._render_movers(np.array([i]))
        self.prev[i] = self.now[i]

    def _render_movers(self, envs: np.ndarray) -> None:
        """Paint the movers' footprints of ``envs`` into ``self.now`` (all at once)."""
        h, w = self.shape
        self.now[envs] = False
        on = self.m_on[envs]  # [E, M]
        if not on.any():
            return
        rad = self.m_radius[envs][:, :, None]  # [E, M, 1]
        r = self.m_rc[envs][:, :, None, 0] + _FOOT[None, None, :, 0]  # [E, M, 9]
        c = self.m_rc[envs][:, :, None, 1] + _FOOT[None, None, :, 1]
        use = on[:, :, None] & (rad >= np.abs(_FOOT).max(axis=1)[None, None, :])
        use &= (r >= 0) & (r < h) & (c >= 0) & (c < w)
        e = np.broadcast_to(envs[:, None, None], r.shape)
        self.now[e[use], r[use], c[use]] = True

    def _move_movers(self) -> None:
        """Each mover keeps its heading or turns; never onto a blocked cell or the robot."""
        if not self.m_on.any():
            return
        n, h, w = self.occ.shape
        # validity of all 8 directions for all movers: [N, M, 8]
        cand = self.m_rc[:, :, None, :] + _MOVER_DIRS[None, None]
        valid = np.ones(cand.shape[:3], dtype=bool)
        rad = self.m_radius[:, :, None]
        nn = np.arange(n)[:, None, None]
        for dr, dc in _FOOT:
            use = rad >= max(abs(dr), abs(dc))
            r = cand[..., 0] + dr
            c = cand[..., 1] + dc
            inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
            blocked = ~inside | self.occ[nn, np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)]
            hits_robot = (r == self.robot[:, None, None, 0]) & (c == self.robot[:, None, None, 1])
            valid &= ~(use & (blocked | hits_robot))
        moving = self.m_on & (self._rng.random(self.m_on.shape) < self.m_p)
        keep_ok = np.take_along_axis(valid, self.m_dir[:, :, None], axis=2)[..., 0]
        turn = ~keep_ok | (self._rng.random(self.m_on.shape) < 0.1)
        # random valid new direction where turning
        scores = self._rng.random(valid.shape) + valid * 1.0
        new_dir = np.argmax(scores, axis=2)
        new_ok = np.take_along_axis(valid, new_dir[:, :, None], axis=2)[..., 0]
        self.m_dir = np.where(turn & new_ok, new_dir, self.m_dir)
        go = moving & np.where(turn, new_ok, keep_ok)
        self.m_rc = np.where(go[..., None], self.m_rc + _MOVER_DIRS[self.m_dir], self.m_rc)

    # -- observations ---------------------------------------------------------------------

    def _observe(self) -> np.ndarray:
        if self.mode == "paper2":
            return build_paper2(self.spec, self.robot)
        return build_egocentric(self.spec, self.occ, self.cost, self.cell_m, self.robot, self.goal,
                                self.now, self.prev, self.prev_move)

    # -- Gymnasium vector API -------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._cursor = np.arange(self.num_envs) - self.num_envs
        for i in range(self.num_envs):
            self._load(i, self._next_episode(i))
        return self._observe(), {}

    def _step_core(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance every env one step without resetting; returns rewards, term, trunc, success, collided."""
        a = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        if (a < 0).any() or (a >= self.n_actions).any():
            raise GridEnvError(f"actions must be in [0, {self.n_actions}), got {a.min()}..{a.max()}")
        n, h, w = self.occ.shape
        idx = np.arange(n)
        d = self.deltas[a]
        target = self.robot + d
        tr, tc = np.clip(target[:, 0], 0, h - 1), np.clip(target[:, 1], 0, w - 1)
        static_hit = ~grid_moves.moves_allowed(self.occ, self.robot, d)  # off the map, a blocked cell or a cut corner
        mover_hit = ~static_hit & self.now[idx, tr, tc]
        collided = static_hit | mover_hit
        moved = ~collided
        before_m = self.cost[idx, self.robot[:, 0], self.robot[:, 1]]
        self.robot = np.where(moved[:, None], target, self.robot)
        after_m = self.cost[idx, self.robot[:, 0], self.robot[:, 1]]
        success = moved & (self.robot[:, 0] == self.goal[:, 0]) & (self.robot[:, 1] == self.goal[:, 1])
        length_cells = np.hypot(d[:, 0], d[:, 1])
        if self.mode == "paper2":
            rp = self.paper2_reward
            manhattan_before = np.abs(self.goal - (self.robot - np.where(moved[:, None], d, 0))).sum(axis=1)
            manhattan_after = np.abs(self.goal - self.robot).sum(axis=1)
            step = np.where(manhattan_after < manhattan_before, rp.closer, rp.farther)
            reward = np.where(collided, rp.collision, np.where(success, rp.goal, step))
        else:
            rg = self.general_reward
            stay = a == self.stay_action
            new_heading = np.arctan2(d[:, 0], d[:, 1])
            turn = np.where(stay, 0.0, np.angle(np.exp(1j * (new_heading - self.heading))))
            time_s, energy_j = step_time_energy(length_cells, turn, self.cell_m, stay)
            tick_s = self.cell_m / EPUCK.max_speed_mps
            tick_j = DRIVE_POWER_W * tick_s
            progress = np.where(moved, (before_m - after_m) / self.cell_m, 0.0)
            reward = (rg.progress_per_cell * progress + rg.time_per_tick * time_s / tick_s
                      + rg.energy_per_tick_energy * energy_j / tick_j)
            reward = np.where(collided, rg.collision, reward + np.where(success, rg.goal, 0.0))
            self.heading = np.where(moved & ~stay, new_heading, self.heading)
            self.energy_j += energy_j
            self.prev_move = a.copy()
        self.path_m += np.where(moved, length_cells * self.cell_m, 0.0)
        self.steps += 1
        if self.mode == "general":
            self.prev = self.now.copy()
            self._move_movers()
            self._render_movers(idx)
        ends = collided if (self.mode == "general" or self.paper2_reward.collision_ends) else np.zeros(n, dtype=bool)
        terminated = ends | success
        truncated = ~terminated & (self.steps >= self.max_steps)
        return reward.astype(np.float32), terminated, truncated, success, collided

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        reward, terminated, truncated, success, collided = self._step_core(actions)
        obs = self._observe()
        done = terminated | truncated
        info: dict[str, Any] = {"is_success": success, "collided": collided,
                                "path_m": self.path_m.copy(), "energy_j": self.energy_j.copy(),
                                "steps": self.steps.copy()}
        if done.any():
            info["final_obs"] = np.where(done[:, None], obs, np.nan).astype(np.float32)
            info["_final_obs"] = done
            for i in np.nonzero(done)[0]:
                self._load(int(i), self._next_episode(int(i)))
            obs = np.where(done[:, None], self._observe(), obs)
        return obs, reward, terminated, truncated, info

    def free_moves(self) -> np.ndarray:
        """bool ``[N, n_actions]``: which moves would not hit a static cell or a mover now."""
        n, h, w = self.occ.shape
        out = np.zeros((n, self.n_actions), dtype=bool)
        idx = np.arange(n)
        for k, d in enumerate(self.deltas):
            t = self.robot + d
            tr, tc = np.clip(t[:, 0], 0, h - 1), np.clip(t[:, 1], 0, w - 1)
            out[:, k] = grid_moves.moves_allowed(self.occ, self.robot, d) & ~self.now[idx, tr, tc]
        return out


class GridNavEnv(gym.Env):
    """One grid navigation env (a ``GridVecEnv`` of one, no autoreset): the Gymnasium API."""

    metadata = {"render_modes": []}

    def __init__(self, mode: str = "general", **kwargs: Any) -> None:
        self._vec = GridVecEnv(1, mode, **kwargs)
        self.observation_space = self._vec.single_observation_space
        self.action_space = self._vec.single_action_space
        self.spec_obs = self._vec.spec

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:
            self._vec._rng = np.random.default_rng(seed)
        elif not hasattr(self, "_seeded"):
            self._vec._rng = np.random.default_rng(int(self.np_random.integers(2**31)))
        self._seeded = True
        self._vec._load(0, self._vec._next_episode(0))
        return self._vec._observe()[0], {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward, terminated, truncated, success, collided = self._vec._step_core(np.array([action]))
        info = {"is_success": bool(success[0]), "collided": bool(collided[0]),
                "path_m": float(self._vec.path_m[0]), "energy_j": float(self._vec.energy_j[0])}
        return self._vec._observe()[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info


# ----------------------------------------------------------------------------- factories


def _procedural_from_kwargs(kwargs: dict) -> ProceduralMaps:
    keys = {k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()}
    return ProceduralMaps(**keys)


def make_paper2_vec(num_envs: int, seed: int | None = None, scenario: str = "greenhouse",
                    region: str = "all", max_steps: int = 100, collision_ends: bool = True) -> GridVecEnv:
    """Paper-2 training env: random start among ``region``'s free cells, every episode."""
    episodes = paper2_episodes(load_scenario(scenario), region, max_steps)
    env = _RandomEpisodeVecEnv(num_envs, "paper2", episodes=episodes, seed=seed,
                               paper2_reward=Paper2Reward(collision_ends=collision_ends))
    return env


def make_paper2_eval(seed: int | None = None, scenario: str = "greenhouse", region: str = "all",
                     max_steps: int = 100) -> GridVecEnv:
    """Paper-2 test env: one env per free start cell (the whole greenhouse by default)."""
    episodes = paper2_episodes(load_scenario(scenario), "all", max_steps)
    return GridVecEnv(len(episodes), "paper2", episodes=episodes, seed=seed)


def make_general_vec(num_envs: int, seed: int | None = None, reward: dict | None = None, **procedural: Any) -> GridVecEnv:
    """General-mode training env; ``reward`` overrides ``GeneralReward`` weights, e.g.
    ``{"progress_per_cell": 0}`` for a sparse reward (goal, collision, time, energy only)."""
    return GridVecEnv(num_envs, "general", procedural=_procedural_from_kwargs(procedural), seed=seed,
                      general_reward=GeneralReward(**(reward or {})))


def make_general_eval(seed: int | None = None, episodes: int = 200, reward: dict | None = None,
                      **procedural: Any) -> GridVecEnv:
    """A fixed set of ``episodes`` procedural maps drawn from ``seed`` (held out from training seeds)."""
    maps = _procedural_from_kwargs(procedural)
    rng = np.random.default_rng([seed or 0, 7919])
    eps = [maps.draw(rng) for _ in range(episodes)]
    return GridVecEnv(episodes, "general", episodes=eps, seed=seed, general_reward=GeneralReward(**(reward or {})))


class _RandomEpisodeVecEnv(GridVecEnv):
    """Draws each episode uniformly from the fixed list (paper-2 random starts)."""

    def _next_episode(self, i: int) -> Episode:
        assert self.episodes is not None
        return self.episodes[int(self._rng.integers(len(self.episodes)))]


ENV_IDS = {
    "epuck/GridPaper2-v0": (make_paper2_vec, make_paper2_eval, "paper2"),
    "epuck/GridGeneral-v0": (make_general_vec, make_general_eval, "general"),
}


def _single_paper2(**kwargs: Any) -> GridNavEnv:
    episodes = paper2_episodes(load_scenario(kwargs.pop("scenario", "greenhouse")), kwargs.pop("region", "all"),
                               kwargs.pop("max_steps", 100))
    env = GridNavEnv.__new__(GridNavEnv)
    env._vec = _RandomEpisodeVecEnv(1, "paper2", episodes=episodes, **kwargs)
    env.observation_space = env._vec.single_observation_space
    env.action_space = env._vec.single_action_space
    env.spec_obs = env._vec.spec
    return env


def _single_general(**kwargs: Any) -> GridNavEnv:
    seed = kwargs.pop("seed", None)
    return GridNavEnv("general", procedural=_procedural_from_kwargs(kwargs), seed=seed)


def register() -> None:
    """Register the single-env ids with Gymnasium (``gym.make("epuck/GridGeneral-v0")``)."""
    if "epuck/GridGeneral-v0" not in gym.registry:
        gym.register("epuck/GridGeneral-v0", entry_point=_single_general)
        gym.register("epuck/GridPaper2-v0", entry_point=_single_paper2)


register()
