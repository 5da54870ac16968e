"""The grid environments' factories (what the trainers build) and their Gymnasium registration.

``ENV_IDS`` maps each Gymnasium id to its training factory, its evaluation factory and its
mode; ``register()`` (called on import, of this module or of ``twin.gridenv``) registers the
single-env ids so that ``gym.make("epuck/GridGeneral-v0")`` works.

The env classes are imported inside the functions: ``twin.gridenv`` re-exports this
module's names, so a top-level import of it here would be circular.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from models.scenario import load_scenario
from twin.grid_episodes import ProceduralMaps, paper2_episodes
from twin.grid_rewards import GeneralReward, Paper2Reward

if TYPE_CHECKING:
    from twin.gridenv import GridNavEnv, GridVecEnv


def _procedural_from_kwargs(kwargs: dict) -> ProceduralMaps:
    keys = {k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()}
    return ProceduralMaps(**keys)


def make_paper2_vec(num_envs: int, seed: int | None = None, scenario: str = "greenhouse",
                    region: str = "all", max_steps: int = 100, collision_ends: bool = True) -> GridVecEnv:
    """Paper-2 training env: random start among ``region``'s free cells, every episode."""
    from twin.gridenv import RandomEpisodeVecEnv

    episodes = paper2_episodes(load_scenario(scenario), region, max_steps)
    return RandomEpisodeVecEnv(num_envs, "paper2", episodes=episodes, seed=seed,
                               paper2_reward=Paper2Reward(collision_ends=collision_ends))


def make_paper2_eval(seed: int | None = None, scenario: str = "greenhouse", region: str = "all",
                     max_steps: int = 100) -> GridVecEnv:
    """Paper-2 test env: one env per free start cell (the whole greenhouse by default)."""
    from twin.gridenv import GridVecEnv

    episodes = paper2_episodes(load_scenario(scenario), "all", max_steps)
    return GridVecEnv(len(episodes), "paper2", episodes=episodes, seed=seed)


def make_general_vec(num_envs: int, seed: int | None = None, reward: dict | None = None, **procedural: Any) -> GridVecEnv:
    """General-mode training env; ``reward`` overrides ``GeneralReward`` weights, e.g.
    ``{"progress_per_cell": 0}`` for a sparse reward (goal, collision, time, energy only)."""
    from twin.gridenv import GridVecEnv

    return GridVecEnv(num_envs, "general", procedural=_procedural_from_kwargs(procedural), seed=seed,
                      general_reward=GeneralReward(**(reward or {})))


def make_general_eval(seed: int | None = None, episodes: int = 200, reward: dict | None = None,
                      **procedural: Any) -> GridVecEnv:
    """A fixed set of ``episodes`` procedural maps drawn from ``seed`` (held out from training seeds)."""
    from twin.gridenv import GridVecEnv

    maps = _procedural_from_kwargs(procedural)
    rng = np.random.default_rng([seed or 0, 7919])
    eps = [maps.draw(rng) for _ in range(episodes)]
    return GridVecEnv(episodes, "general", episodes=eps, seed=seed, general_reward=GeneralReward(**(reward or {})))


ENV_IDS = {
    "epuck/GridPaper2-v0": (make_paper2_vec, make_paper2_eval, "paper2"),
    "epuck/GridGeneral-v0": (make_general_vec, make_general_eval, "general"),
}


def _single_paper2(**kwargs: Any) -> GridNavEnv:
    from twin.gridenv import GridNavEnv, RandomEpisodeVecEnv

    episodes = paper2_episodes(load_scenario(kwargs.pop("scenario", "greenhouse")), kwargs.pop("region", "all"),
                               kwargs.pop("max_steps", 100))
    return GridNavEnv("paper2", vec=RandomEpisodeVecEnv(1, "paper2", episodes=episodes, **kwargs))


def _single_general(**kwargs: Any) -> GridNavEnv:
    from twin.gridenv import GridNavEnv

    seed = kwargs.pop("seed", None)
    return GridNavEnv("general", procedural=_procedural_from_kwargs(kwargs), seed=seed)


def register() -> None:
    """Register the single-env ids with Gymnasium (``gym.make("epuck/GridGeneral-v0")``)."""
    if "epuck/GridGeneral-v0" not in gym.registry:
        gym.register("epuck/GridGeneral-v0", entry_point=_single_general)
        gym.register("epuck/GridPaper2-v0", entry_point=_single_paper2)


register()
