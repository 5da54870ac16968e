"""What a grid step costs and earns: the e-puck energy of a step and the two modes' rewards.

Used by the grid environments (``twin.gridenv``; the modes are described there).

``paper2`` (``Paper2Reward``) -- the federated-DQN paper (seed 001_*). The paper's reward
equation (its eq. 1) did not survive in our copy; the text says the reward depends on the
action performed and its outcome. We use four outcomes: reaching the charger +1 (episode
ends), hitting a plant or a wall -1 (episode ends, the robot stays), a move that brings the
robot closer to the charger +0.1, one that takes it farther -0.1 ("closer" in Manhattan
cells, which the robot knows from its own (x, y) and the charger's, without a map).

``general`` (``GeneralReward``) -- the PDQN planner (seed 000_* sect. 4.2). Reward per step:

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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.constants import EPUCK

# ----------------------------------------------------------------------------- energy

BASE_POWER_W = EPUCK.electronics_power_w + EPUCK.camera_power_w  # always on


def _drive_power_w() -> float:
    """Electrical power [W] with both wheels at top speed against the rolling load."""
    motor = EPUCK.motor_electrical_power_w(EPUCK.max_wheel_speed_radps, EPUCK.rolling_torque_nm)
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


# ----------------------------------------------------------------------------- rewards


@dataclass(frozen=True)
class GeneralReward:
    """Weights of the general mode's reward (see the module docstring)."""

    goal: float = 1.0
    collision: float = -1.0
    progress_per_cell: float = 0.1
    time_per_tick: float = -0.02
    energy_per_tick_energy: float = -0.03

    def step_reward(self, progress_cells: np.ndarray, time_s: np.ndarray, energy_j: np.ndarray, cell_m: np.ndarray,
                    collided: np.ndarray, success: np.ndarray) -> np.ndarray:
        """Rewards of one step of N envs: the weighted progress, time and energy, or collision, plus goal."""
        tick_s = cell_m / EPUCK.max_speed_mps
        tick_j = DRIVE_POWER_W * tick_s
        reward = (self.progress_per_cell * progress_cells + self.time_per_tick * time_s / tick_s
                  + self.energy_per_tick_energy * energy_j / tick_j)
        return np.where(collided, self.collision, reward + np.where(success, self.goal, 0.0))


@dataclass(frozen=True)
class Paper2Reward:
    """Rewards of the paper-2 mode's four outcomes (see the module docstring)."""

    goal: float = 1.0
    collision: float = -1.0
    closer: float = 0.1
    farther: float = -0.1
    collision_ends: bool = True  # False: the robot stays where it was and the episode goes on

    def step_reward(self, before_rc: np.ndarray, after_rc: np.ndarray, goal_rc: np.ndarray,
                    collided: np.ndarray, success: np.ndarray) -> np.ndarray:
        """Rewards of one step of N envs from the cells ``[N, 2]`` before and after it."""
        closer = np.abs(goal_rc - after_rc).sum(axis=1) < np.abs(goal_rc - before_rc).sum(axis=1)
        step = np.where(closer, self.closer, self.farther)
        return np.where(collided, self.collision, np.where(success, self.goal, step))
