"""Every scheduler by name, with one signature: ``run(evaluator, X0, budget, seed) -> RunResult``.

``X0`` is the shared initial population (eq. 1-2, ``mopfoa.initial_population``); the
constructive heuristics ignore it and the budget (they spend one evaluation).
"""

from __future__ import annotations

from functools import partial
from typing import Callable

from ground.scheduling import baselines, heuristics
from ground.scheduling.mopfoa import RunResult, mopfoa

Algorithm = Callable[..., RunResult]

ALGORITHMS: dict[str, Algorithm] = {
    "mopfoa": mopfoa,
    "mopfoa-elitist": partial(mopfoa, elitist=True),
    "puma-only": partial(mopfoa, phases=("puma",)),
    "pufferfish-only": partial(mopfoa, phases=("pufferfish",)),
    "nsga2": baselines.nsga2,
    "moead": baselines.moead,
    "ooa": baselines.ooa,
    "hbo": baselines.hbo,
    "random": baselines.random_search,
    "greedy": heuristics.greedy,
    "auction": heuristics.auction,
}

DEFAULT_POPULATION = 40
DEFAULT_ITERATIONS = 50  # MOPFOA iterations
DEFAULT_BUDGET = DEFAULT_POPULATION * (1 + 2 * DEFAULT_ITERATIONS)  # 4040 evaluations
