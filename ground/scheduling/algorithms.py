"""Every scheduler by name, with one signature: ``run(evaluator, X0, budget, seed) -> RunResult``.

``X0`` is the shared initial population (eq. 1-2, ``mopfoa.initial_population``); the
constructive heuristics ignore it and the budget (they spend one evaluation). ``mopfoa`` is
the default scheduler (``mopfoa_routes``); ``mopfoa-paper`` is the first paper's algorithm
as published (``mopfoa.mopfoa``), ``mopfoa-elitist``, ``puma-only`` and ``pufferfish-only``
its variant and ablations on the same random keys.
"""

from __future__ import annotations

from functools import partial
from typing import Callable

from ground.scheduling import baselines, heuristics
from ground.scheduling.mopfoa import RunResult, mopfoa
from ground.scheduling.mopfoa_routes import mopfoa_routes

Algorithm = Callable[..., RunResult]

ALGORITHMS: dict[str, Algorithm] = {
    "mopfoa": mopfoa_routes,  # the default: MOPFOA's phases on routes (mopfoa_routes)
    "mopfoa-paper": mopfoa,  # the first paper's eq. 1-8 on random keys, as published
    "mopfoa-elitist": partial(mopfoa, elitist=True),
    "puma-only": partial(mopfoa, phases=("puma",)),
    "pufferfish-only": partial(mopfoa, phases=("pufferfish",)),
    "nsga2": baselines.nsga2,
    "age-moea": baselines.age_moea,
    "sms-emoa": baselines.sms_emoa,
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
