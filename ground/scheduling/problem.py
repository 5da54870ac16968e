"""The scheduling problem as an evaluation-counting function and as a pymoo ``Problem``.

``Evaluator`` is what every algorithm here calls: it decodes and evaluates a batch of
decision vectors and counts each vector as one evaluation, refusing to go past its budget
(so "same budget" is enforced, not promised). ``SchedulingProblem`` wraps the same
evaluator as a vectorised pymoo ``Problem`` (bounds [0, 1), four objectives, two
inequality constraints), so pymoo's algorithms run on it unchanged.
"""

from __future__ import annotations

import numpy as np
from pymoo.core.problem import Problem

from ground.scheduling.decoder import CONSTRAINTS, OBJECTIVES, Evaluation, evaluate
from ground.scheduling.errors import SchedulingError
from ground.scheduling.instance import Instance
from ground.scheduling.recharge import RechargePolicy

UPPER = 1.0 - 1e-9  # keys live in [0, 1)


class BudgetExceeded(SchedulingError):
    """An algorithm asked for more evaluations than its budget."""


class Evaluator:
    def __init__(self, instance: Instance, policy: RechargePolicy | None = None, budget: int | None = None) -> None:
        self.instance = instance
        self.policy = policy or RechargePolicy()
        self.budget = budget
        self.n_eval = 0
        self.n_var = instance.n_var
        self.lower = np.zeros(self.n_var)
        self.upper = np.full(self.n_var, UPPER)

    @property
    def remaining(self) -> int | None:
        return None if self.budget is None else self.budget - self.n_eval

    def __call__(self, X: np.ndarray) -> Evaluation:
        X = np.atleast_2d(X)
        if self.budget is not None and self.n_eval + len(X) > self.budget:
            raise BudgetExceeded(f"{len(X)} more evaluations would pass the budget of {self.budget} "
                                 f"({self.n_eval} used)")
        self.n_eval += len(X)
        return evaluate(self.instance, np.clip(X, self.lower, self.upper), self.policy)


class SchedulingProblem(Problem):
    """pymoo view of an instance: ``out["F"]`` objectives, ``out["G"]`` constraints (<= 0)."""

    def __init__(self, instance: Instance, policy: RechargePolicy | None = None, budget: int | None = None) -> None:
        self.evaluator = Evaluator(instance, policy, budget)
        super().__init__(n_var=instance.n_var, n_obj=len(OBJECTIVES), n_ieq_constr=len(CONSTRAINTS),
                         xl=0.0, xu=UPPER, vtype=float)

    def _evaluate(self, X, out, *args, **kwargs):
        result = self.evaluator(X)
        out["F"] = result.F
        out["G"] = result.G
