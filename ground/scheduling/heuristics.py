"""Constructive baselines: one schedule each, decoded (with recharge insertion) like any other.

- **Greedy nearest task**: the robot that is free first takes the unassigned task whose
  start is nearest (shortest path) to where it is; repeat.
- **Sequential single-item auction** (Koenig, Tovey, Lagoudakis et al., "The power of
  sequential single-item auctions for agent coordination", AAAI 2006; fleet managers such
  as Open-RMF dispatch a task to the lowest bid in the same way): each round every robot
  bids, for every unassigned task, the increase of its route's duration if it inserted
  the task at its best position; the lowest bid over all robots and tasks wins; repeat.

Both plan with travel and service times only (the decoder then inserts the charging
stops), and spend one evaluation. Their fronts are single points.
"""

from __future__ import annotations

import time

import numpy as np

from ground.scheduling.decoder import encode_routes
from ground.scheduling.instance import Instance
from ground.scheduling.mopfoa import RunResult
from ground.scheduling.problem import Evaluator


def _job_s(inst: Instance) -> np.ndarray:
    """[n] time of each job from its start node on: service, drive to drop zone, release."""
    s, e = inst.task_start_node, inst.task_end_node
    return inst.task_service_s + inst.distance_m[s, e] / inst.energy.cruise_speed_mps + inst.task_release_s


def greedy_routes(inst: Instance) -> list[list[int]]:
    v = inst.energy.cruise_speed_mps
    D = inst.distance_m
    job_s = _job_s(inst)
    node = list(inst.robot_node)
    free_s = [0.0] * inst.n_robots
    routes: list[list[int]] = [[] for _ in range(inst.n_robots)]
    left = set(range(inst.n_tasks))
    while left:
        r = min(range(inst.n_robots), key=lambda i: (free_s[i], i))
        cand = sorted(left)
        k = cand[int(np.argmin(D[node[r], inst.task_start_node[cand]]))]
        free_s[r] = max(free_s[r] + D[node[r], inst.task_start_node[k]] / v, inst.task_earliest_s[k]) + job_s[k]
        node[r] = int(inst.task_end_node[k])
        routes[r].append(k)
        left.discard(k)
    return routes


def auction_routes(inst: Instance) -> list[list[int]]:
    v = inst.energy.cruise_speed_mps
    D = inst.distance_m / v  # travel times [s]
    job_s = _job_s(inst)
    S, E = inst.task_start_node, inst.task_end_node
    routes: list[list[int]] = [[] for _ in range(inst.n_robots)]
    left = np.arange(inst.n_tasks)
    while len(left):
        best = (np.inf, 0, 0, 0)  # (bid [s], robot, task, position)
        for r in range(inst.n_robots):
            route = routes[r]
            # the nodes before each insertion slot (robot start or a job's end) and after it
            before = np.array([inst.robot_node[r]] + [E[k] for k in route])
            after = np.array([S[k] for k in route] + [-1])
            into = D[before[:, None], S[left][None, :]] + job_s[left][None, :]
            out = np.where(after[:, None] >= 0, D[E[left][None, :], np.maximum(after, 0)[:, None]], 0.0)
            was = np.where(after >= 0, D[before, np.maximum(after, 0)], 0.0)
            bid = into + out - was[:, None]  # [slots, tasks]
            pos, col = np.unravel_index(int(np.argmin(bid)), bid.shape)
            if bid[pos, col] < best[0]:
                best = (float(bid[pos, col]), r, int(left[col]), int(pos))
        _, r, k, pos = best
        routes[r].insert(pos, k)
        left = left[left != k]
    return routes


def _single(name: str, evaluator: Evaluator, routes: list[list[int]], start: float) -> RunResult:
    x = encode_routes(routes, evaluator.instance.n_tasks)[None, :]
    result = evaluator(x)
    return RunResult(name, x, result.F, result.CV, evaluator.n_eval, time.perf_counter() - start)


def greedy(evaluator: Evaluator, X0=None, budget: int | None = None, seed: int = 0) -> RunResult:
    start = time.perf_counter()
    return _single("greedy", evaluator, greedy_routes(evaluator.instance), start)


def auction(evaluator: Evaluator, X0=None, budget: int | None = None, seed: int = 0) -> RunResult:
    start = time.perf_counter()
    return _single("auction", evaluator, auction_routes(evaluator.instance), start)
