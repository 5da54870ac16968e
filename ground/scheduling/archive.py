"""Pareto dominance under constraints, and a bounded Pareto archive.

*Constrained dominance* (Deb 2000): a dominates b when a is feasible and b is not, or both
are infeasible and a violates less, or both are feasible and a is no worse in every
objective and better in one. Every multi-objective search here (MOPFOA, its ablations,
OOA, HBO, random search) uses it for "better", and keeps every solution it evaluates in a
``ParetoArchive``: the non-dominated set, truncated to ``capacity`` by repeatedly dropping
the member with the smallest crowding distance (NSGA-II's measure, objectives normalised
by the archive's own range; extreme points have infinite crowding and are never dropped).
"""

from __future__ import annotations

import numpy as np

FEASIBLE_TOL = 1e-9


def dominates(Fa: np.ndarray, CVa: np.ndarray, Fb: np.ndarray, CVb: np.ndarray) -> np.ndarray:
    """Elementwise (broadcasting) constrained dominance of a over b; F [..., M], CV [...]."""
    fa, fb = CVa <= FEASIBLE_TOL, CVb <= FEASIBLE_TOL
    pareto = np.all(Fa <= Fb, axis=-1) & np.any(Fa < Fb, axis=-1)
    return (fa & ~fb) | (~fa & ~fb & (CVa < CVb)) | (fa & fb & pareto)


def dominance_matrix(F: np.ndarray, CV: np.ndarray) -> np.ndarray:
    """[K, K] boolean, [i, j] true when i dominates j."""
    return dominates(F[:, None, :], CV[:, None], F[None, :, :], CV[None, :])


def nondominated(F: np.ndarray, CV: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated members (exact duplicates: the first one kept)."""
    if len(F) == 0:
        return np.zeros(0, dtype=int)
    dominated = dominance_matrix(F, CV).any(axis=0)
    keep = np.flatnonzero(~dominated)
    # drop exact duplicates in objective space
    _, first = np.unique(np.column_stack([F[keep], CV[keep]]), axis=0, return_index=True)
    return keep[np.sort(first)]


def crowding_distance(F: np.ndarray) -> np.ndarray:
    K, M = F.shape
    if K <= 2:
        return np.full(K, np.inf)
    span = F.max(axis=0) - F.min(axis=0)
    span[span <= 0] = 1.0
    crowd = np.zeros(K)
    for m in range(M):
        order = np.argsort(F[:, m], kind="stable")
        f = F[order, m] / span[m]
        crowd[order[0]] = crowd[order[-1]] = np.inf
        crowd[order[1:-1]] += f[2:] - f[:-2]
    return crowd


def rank_and_crowding(F: np.ndarray, CV: np.ndarray) -> np.ndarray:
    """An order of the population, best first: non-dominated rank, then crowding (descending)."""
    K = len(F)
    dom = dominance_matrix(F, CV)
    rank = np.full(K, -1)
    remaining = np.ones(K, dtype=bool)
    level = 0
    while remaining.any():
        sub = np.flatnonzero(remaining)
        front = sub[~dom[np.ix_(sub, sub)].any(axis=0)]
        rank[front] = level
        remaining[front] = False
        level += 1
    crowd = np.zeros(K)
    for level in np.unique(rank):
        members = np.flatnonzero(rank == level)
        crowd[members] = crowding_distance(F[members])
    return np.lexsort((-crowd, rank))


class ParetoArchive:
    """The non-dominated solutions seen so far, at most ``capacity`` of them."""

    def __init__(self, n_var: int, n_obj: int, capacity: int = 100) -> None:
        self.capacity = capacity
        self.X = np.zeros((0, n_var))
        self.F = np.zeros((0, n_obj))
        self.CV = np.zeros(0)

    def __len__(self) -> int:
        return len(self.F)

    def add(self, X: np.ndarray, F: np.ndarray, CV: np.ndarray) -> None:
        X = np.vstack([self.X, X])
        F = np.vstack([self.F, F])
        CV = np.concatenate([self.CV, CV])
        keep = nondominated(F, CV)
        X, F, CV = X[keep], F[keep], CV[keep]
        while len(F) > self.capacity:
            crowd = crowding_distance(F)
            drop = int(np.argmin(crowd))
            X, F, CV = np.delete(X, drop, 0), np.delete(F, drop, 0), np.delete(CV, drop)
        self.X, self.F, self.CV = X, F, CV
