"""Population baselines on the same problem, budget and initial population as MOPFOA.

- **OOA**, the Osprey Optimization Algorithm (M. Dehghani, P. Trojovsky, "Osprey
  optimization algorithm: A new bio-inspired metaheuristic algorithm for solving
  engineering optimization problems", Frontiers in Mechanical Engineering 8:1126450,
  2023). Phase 1 (hunting): the fish set FP_i = {X_k : F_k < F_i} U {X_best}, a random fish
  SF, x1 = x + r (SF - I x), I in {1, 2}; greedy. Phase 2 (carrying the fish):
  x2 = x + (lb + r (ub - lb)) / t, t the iteration; greedy. Two evaluations per member per
  iteration, like MOPFOA.
- **HBO**, the Heap-Based Optimizer (Q. Askari, M. Saeed, I. Younas, "Heap-based
  optimizer inspired by corporate rank hierarchy for global optimization", Expert
  Systems with Applications 161:113702, 2020). The population sits in a 3-ary heap by
  fitness; every member but the root moves per dimension towards its boss B (parent),
  a random colleague S (same level) or stays (self-contribution):
  p <= p1: x = B + g l |B - x|; p <= p2: x = S + g l |S - x| if S is better, else
  x + g l |S - x|; else unchanged, with l = 2r - 1, g = |2 - (t mod T/C) / (T/4C)|,
  C = T/25 cycles, p1 = 1 - t/T, p2 = p1 + (1 - p1)/2; greedy. One evaluation per
  non-root member per iteration.
- **Random search**: the initial population, then uniform samples up to the budget.
- **NSGA-II**, **AGE-MOEA** (Panichella, "An adaptive evolutionary algorithm based on
  non-Euclidean geometry for many-objective optimization", GECCO 2019), **SMS-EMOA**
  (Beume, Naujoks, Emmerich, "SMS-EMOA: multiobjective selection based on dominated
  hypervolume", EJOR 181(3), 2007) and **MOEA/D** from pymoo with their default operators
  (SBX + polynomial mutation; SMS-EMOA's survival drops the least hypervolume contributor
  of the last front; MOEA/D with Tchebycheff decomposition and the Riesz s-energy reference
  directions, as many as the population). pymoo's own ``("n_eval", budget)`` termination
  keeps the budget (with the budget a multiple of the population it lands on it exactly;
  the count is reported). pymoo's AGE-MOEA imports numba only to compile three small
  helpers; where numba is not installed (it is no dependency of this project) they run
  as plain numpy (``_pymoo_age``: same results, slower). pymoo's MOEA/D takes no constraints, so it optimises the
  objectives plus a static penalty (1000 x total violation); its final population is then
  read out with the true objectives and constraints.

Multi-objective adaptations, the same as MOPFOA's: "F_k < F_i" is constrained Pareto
dominance, X_best is a random member of the Pareto archive, greedy acceptance keeps the
new position unless the old one dominates it, and the result is the archive of
everything evaluated. For HBO's heap the population is ordered by non-dominated rank and
crowding (NSGA-II's ranking) at each iteration, which is the heap property restored.

The first paper also compares with "PCO", which it never defines or cites; several
published algorithms share the acronym (particle collision, plant competition, parallel
chaos optimisation...), so it is left out.
"""

from __future__ import annotations

import time

import numpy as np

from ground.scheduling.archive import ParetoArchive, dominates, rank_and_crowding
from ground.scheduling.errors import SchedulingError
from ground.scheduling.mopfoa import RunResult, _Accepting
from ground.scheduling.problem import Evaluator, SchedulingProblem


def ooa(evaluator: Evaluator, X0: np.ndarray, budget: int, seed: int, archive_capacity: int = 100) -> RunResult:
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    state = _Accepting(evaluator, X0, archive_capacity)
    lb, ub = evaluator.lower, evaluator.upper
    M, n = X0.shape
    used, t = M, 0
    while used < budget:
        t += 1
        for phase in (1, 2):
            members = np.arange(min(M, budget - used))
            if len(members) == 0:
                break
            Y = state.Y[members]
            r = rng.random((len(members), n))
            if phase == 1:
                PQ = state.pick_better(rng)
                # FP_i also always holds the best: with probability 1 / (|better| + 1) take an archive member
                for j in members:
                    n_better = int(dominates(state.F, state.CV, state.F[j], state.CV[j]).sum())
                    if n_better and rng.random() < 1.0 / (n_better + 1):
                        PQ[j] = state.archive.X[rng.integers(len(state.archive))]
                I = rng.integers(1, 3, size=(len(members), n))
                Ynew = Y + r * (PQ[members] - I * Y)
            else:
                Ynew = Y + (lb + r * (ub - lb)) / t
            state.offer(Ynew, members)
            used += len(members)
    return state.result("ooa", start)


def hbo(evaluator: Evaluator, X0: np.ndarray, budget: int, seed: int, archive_capacity: int = 100,
        degree: int = 3) -> RunResult:
    M, n = X0.shape
    if M < 2:
        raise SchedulingError(f"HBO needs a population of at least 2, got {M}")
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    state = _Accepting(evaluator, X0, archive_capacity)
    T = max(1, int(np.ceil((budget - M) / max(M - 1, 1))))  # iterations the budget allows
    cycles = max(T / 25.0, 1.0)
    # heap positions 0..M-1 (0 the root); parent of position i is (i - 1) // degree
    parent = np.array([max((i - 1) // degree, 0) for i in range(M)])
    level = np.zeros(M, dtype=int)
    for i in range(1, M):
        level[i] = level[parent[i]] + 1
    used, t = M, 0
    while used < budget:
        t += 1
        order = rank_and_crowding(state.F, state.CV)  # heap position -> member
        period = T / cycles
        gamma = abs(2.0 - (t % period) / (period / 4.0))
        p1 = 1.0 - t / T
        p2 = p1 + (1.0 - p1) / 2.0
        positions = np.arange(1, M)[: budget - used]
        members = order[positions]
        Ynew = state.Y[members].copy()
        for row, pos in enumerate(positions):
            x = state.Y[order[pos]]
            boss = state.Y[order[parent[pos]]]
            peers = np.flatnonzero(level == level[pos])
            peers = peers[peers != pos]
            colleague_pos = rng.choice(peers) if len(peers) else parent[pos]
            colleague = state.Y[order[colleague_pos]]
            colleague_better = bool(dominates(state.F[order[colleague_pos]], state.CV[order[colleague_pos]],
                                              state.F[order[pos]], state.CV[order[pos]]))
            p = rng.random(n)
            lam = 2.0 * rng.random(n) - 1.0
            to_boss = p <= p1
            to_peer = (p > p1) & (p <= p2)
            new = x.copy()
            new[to_boss] = boss[to_boss] + gamma * lam[to_boss] * np.abs(boss[to_boss] - x[to_boss])
            step = gamma * lam[to_peer] * np.abs(colleague[to_peer] - x[to_peer])
            new[to_peer] = (colleague[to_peer] + step) if colleague_better else (x[to_peer] + step)
            Ynew[row] = new
        state.offer(Ynew, members)
        used += len(members)
    return state.result("hbo", start)


def random_search(evaluator: Evaluator, X0: np.ndarray, budget: int, seed: int,
                  archive_capacity: int = 100) -> RunResult:
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    result = evaluator(X0)
    archive = ParetoArchive(X0.shape[1], result.F.shape[1], archive_capacity)
    archive.add(X0, result.F, result.CV)
    used = len(X0)
    while used < budget:
        X = evaluator.lower + rng.random((min(len(X0), budget - used), X0.shape[1])) * (evaluator.upper - evaluator.lower)
        result = evaluator(X)
        archive.add(X, result.F, result.CV)
        used += len(X)
    return RunResult("random", archive.X, archive.F, archive.CV, evaluator.n_eval, time.perf_counter() - start)


def _pymoo_result(name: str, problem: SchedulingProblem, res, start: float) -> RunResult:
    """The final non-dominated set, with duplicates in objective space (keys that decode to
    the same schedule) removed, as every archive here does."""
    pop = res.pop if res.opt is None else res.opt
    X = pop.get("X")
    archive = ParetoArchive(X.shape[1], problem.n_obj, capacity=max(len(X), 1))
    archive.add(X, pop.get("F"), np.maximum(pop.get("G"), 0.0).sum(axis=1))
    return RunResult(name, archive.X, archive.F, archive.CV, problem.evaluator.n_eval, time.perf_counter() - start)


def _run_pymoo(name: str, algorithm_class, evaluator: Evaluator, X0: np.ndarray, budget: int, seed: int) -> RunResult:
    """One of pymoo's algorithms with its defaults, started from ``X0``, for ``budget`` evaluations."""
    from pymoo.optimize import minimize

    start = time.perf_counter()
    problem = SchedulingProblem(evaluator.instance, evaluator.policy)  # pymoo's termination keeps the budget
    algorithm = algorithm_class(pop_size=len(X0), sampling=np.asarray(X0, dtype=float))
    res = minimize(problem, algorithm, ("n_eval", budget), seed=seed, verbose=False)
    return _pymoo_result(name, problem, res, start)


def nsga2(evaluator: Evaluator, X0: np.ndarray, budget: int, seed: int) -> RunResult:
    from pymoo.algorithms.moo.nsga2 import NSGA2

    return _run_pymoo("nsga2", NSGA2, evaluator, X0, budget, seed)


def _pymoo_age():
    """pymoo's ``AGEMOEA`` class, importable without numba: its module asks numba for a
    ``jit`` decorator and three dtypes only, so where numba is not installed a stand-in
    gives it plain numpy ones (put in ``sys.modules`` for that one import, then removed)."""
    import importlib
    import importlib.util
    import sys
    import types

    if "pymoo.algorithms.moo.age" in sys.modules or importlib.util.find_spec("numba") is not None:
        return importlib.import_module("pymoo.algorithms.moo.age").AGEMOEA
    stub = types.ModuleType("numba")
    stub.jit = lambda *args, **kwargs: (lambda f: f)
    stub.intp, stub.boolean, stub.float64 = np.intp, np.bool_, np.float64
    sys.modules["numba"] = stub
    try:
        return importlib.import_module("pymoo.algorithms.moo.age").AGEMOEA
    finally:
        del sys.modules["numba"]


def age_moea(evaluator: Evaluator, X0: np.ndarray, budget: int, seed: int) -> RunResult:
    return _run_pymoo("age-moea", _pymoo_age(), evaluator, X0, budget, seed)


def sms_emoa(evaluator: Evaluator, X0: np.ndarray, budget: int, seed: int) -> RunResult:
    from pymoo.algorithms.moo.sms import SMSEMOA

    return _run_pymoo("sms-emoa", SMSEMOA, evaluator, X0, budget, seed)


_REF_DIRS: dict[tuple[int, int], np.ndarray] = {}


def reference_directions(n_obj: int, n_points: int) -> np.ndarray:
    """Riesz s-energy reference directions (pymoo), cached per size."""
    key = (n_obj, n_points)
    if key not in _REF_DIRS:
        from pymoo.util.ref_dirs import get_reference_directions

        _REF_DIRS[key] = get_reference_directions("energy", n_obj, n_points, seed=1)
    return _REF_DIRS[key]


class _PenalisedProblem(SchedulingProblem):
    """pymoo's MOEA/D accepts no constraints: it gets every objective plus
    ``PENALTY x total violation`` (a static penalty; feasible points are unchanged)."""

    PENALTY = 1e3

    def __init__(self, instance, policy, budget) -> None:
        super().__init__(instance, policy, budget)
        self.n_ieq_constr = 0

    def _evaluate(self, X, out, *args, **kwargs):
        result = self.evaluator(X)
        out["F"] = result.F + self.PENALTY * result.CV[:, None]


def moead(evaluator: Evaluator, X0: np.ndarray, budget: int, seed: int) -> RunResult:
    from pymoo.algorithms.moo.moead import MOEAD
    from pymoo.optimize import minimize

    from ground.scheduling.decoder import evaluate

    start = time.perf_counter()
    problem = _PenalisedProblem(evaluator.instance, evaluator.policy, None)  # pymoo's termination keeps the budget
    ref_dirs = reference_directions(problem.n_obj, len(X0))
    algorithm = MOEAD(ref_dirs, n_neighbors=min(15, len(X0)), sampling=np.asarray(X0, dtype=float))
    res = minimize(problem, algorithm, ("n_eval", budget), seed=seed, verbose=False)
    X = res.pop.get("X")
    # the final population's true objectives and violations (a read-out, not counted as search)
    true = evaluate(evaluator.instance, X, evaluator.policy)
    archive = ParetoArchive(X.shape[1], true.F.shape[1], capacity=len(X))
    archive.add(X, true.F, true.CV)
    return RunResult("moead", archive.X, archive.F, archive.CV, problem.evaluator.n_eval, time.perf_counter() - start)
