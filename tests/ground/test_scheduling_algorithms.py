"""MOPFOA and the baselines: exact evaluation counts, fronts that beat random keys, pymoo runs."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from ground.scheduling.algorithms import ALGORITHMS
from ground.scheduling.archive import ParetoArchive, dominance_matrix, nondominated
from ground.scheduling.errors import SchedulingError
from ground.scheduling.instance import generate_instance
from ground.scheduling.mopfoa import initial_population, mopfoa
from ground.scheduling.problem import BudgetExceeded, Evaluator, SchedulingProblem


@functools.lru_cache(maxsize=None)
def instance():
    return generate_instance(12, 3, 5)


class CountingEvaluator(Evaluator):
    """Records the size of every batch the algorithm asks for."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.batches = []

    def __call__(self, X):
        self.batches.append(len(np.atleast_2d(X)))
        return super().__call__(X)


@pytest.mark.parametrize("iterations", [1, 3])
def test_mopfoa_spends_two_evaluations_per_member_per_iteration(iterations):
    inst = instance()
    M = 10
    budget = M * (1 + 2 * iterations)
    ev = CountingEvaluator(inst, budget=budget)
    result = mopfoa(ev, initial_population(inst.n_var, M, 0), budget, seed=0)
    assert ev.batches == [M] + [M] * (2 * iterations)
    assert result.n_eval == budget == ev.n_eval


def test_a_budget_that_is_not_a_whole_iteration_is_still_spent_exactly():
    inst = instance()
    ev = CountingEvaluator(inst, budget=37)
    mopfoa(ev, initial_population(inst.n_var, 10, 0), 37, seed=1)
    assert ev.batches == [10, 10, 10, 7]


def test_the_evaluator_refuses_to_pass_its_budget():
    inst = instance()
    ev = Evaluator(inst, budget=5)
    with pytest.raises(BudgetExceeded):
        ev(np.zeros((6, inst.n_var)))


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_every_algorithm_runs_on_the_budget_from_the_shared_population(name):
    inst = instance()
    M, budget = 12, 12 * 5
    X0 = initial_population(inst.n_var, M, 3)
    ev = Evaluator(inst, budget=budget)
    result = ALGORITHMS[name](ev, X0, budget, 3)
    assert 1 <= len(result.F) and result.F.shape[1] == 4 and len(result.X) == len(result.F)
    single = name in ("greedy", "auction")
    assert result.n_eval == (1 if single else budget)
    # what it returns is mutually non-dominated and decodes back to the same objectives
    assert len(nondominated(result.F, result.CV)) == len(result.F)
    again = Evaluator(inst)(result.X)
    assert np.allclose(again.F, result.F)


def test_mopfoa_improves_on_its_initial_population():
    inst = generate_instance(20, 3, 2)
    X0 = initial_population(inst.n_var, 20, 0)
    start = Evaluator(inst)(X0)
    result = mopfoa(Evaluator(inst, budget=20 * 21), X0, 20 * 21, seed=0)
    best_start = start.F[start.CV == 0].min(axis=0)
    assert np.all(result.F[result.CV == 0].min(axis=0) <= best_start)
    assert np.any(result.F[result.CV == 0].min(axis=0) < best_start)
    # every initial member is dominated by, or equal to, a member of the final archive
    dom = dominance_matrix(np.vstack([result.F, start.F]), np.concatenate([result.CV, start.CV]))
    k = len(result.F)
    covered = dom[:k, k:].any(axis=0) | (start.F[:, None, :] == result.F[None]).all(axis=2).any(axis=1)
    assert covered.all()


def test_mopfoa_rejects_unknown_phases():
    inst = instance()
    with pytest.raises(SchedulingError):
        mopfoa(Evaluator(inst), initial_population(inst.n_var, 4, 0), 20, 0, phases=("lion",))


def test_the_pymoo_problem_runs_with_nsga2():
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize

    inst = instance()
    problem = SchedulingProblem(inst)
    res = minimize(problem, NSGA2(pop_size=16), ("n_gen", 4), seed=1, verbose=False)
    assert problem.n_obj == 4 and problem.n_ieq_constr == 2
    assert res.F.ndim == 2 and res.F.shape[1] == 4
    assert problem.evaluator.n_eval == 16 * 4
    assert np.all(res.F > 0)


def test_archive_keeps_the_extremes_when_truncating():
    rng = np.random.default_rng(0)
    t = rng.random(60)
    F = np.column_stack([t, 1 - t])  # all mutually non-dominated
    archive = ParetoArchive(1, 2, capacity=10)
    archive.add(t[:, None], F, np.zeros(60))
    assert len(archive) == 10
    assert archive.F[:, 0].min() == t.min() and archive.F[:, 0].max() == t.max()
    # a dominated point never enters; a feasible point beats any infeasible one
    archive.add(np.array([[0.5]]), np.array([[2.0, 2.0]]), np.zeros(1))
    assert len(archive) == 10 and not (archive.F == 2.0).all(axis=1).any()
    lone = ParetoArchive(1, 2)
    lone.add(np.array([[0.0], [1.0]]), np.array([[0.0, 0.0], [5.0, 5.0]]), np.array([3.0, 0.0]))
    assert lone.F.tolist() == [[5.0, 5.0]]


def test_bench_scores_every_algorithm_against_the_union_of_fronts():
    from ground.bench.schedule import run_instance

    scores = run_instance(8, 2, seed=0, budget=120, algorithms=["mopfoa", "nsga2", "random", "greedy"])
    assert set(scores) == {"mopfoa", "nsga2", "random", "greedy"}
    for name, s in scores.items():
        assert 0.0 <= s["hv"] <= 1.0 and s["igdplus"] >= 0.0
        assert s["n_eval"] == (1 if name == "greedy" else 120)
    # the union's reference front comes from these fronts, so someone is on it
    assert min(s["igdplus"] for s in scores.values()) < max(s["igdplus"] for s in scores.values())
    assert max(s["hv"] for s in scores.values()) > 0.0
