"""Choosing one schedule from a front: by user weights, or the knee point.

Objectives are first normalised to [0, 1] by the front's own ideal and nadir points.

- ``by_weights``: the smallest weighted sum of normalised objectives (weights need not
  sum to 1; they are scaled to).
- ``knee``: the point farthest below the hyperplane through the front's extreme points
  (the objective-wise best points), as in Das (1999) and Deb & Gupta (2011); where those
  extremes do not span a hyperplane (fewer distinct extremes than objectives), the point
  closest to the ideal point.
"""

from __future__ import annotations

import numpy as np

from ground.scheduling.errors import SchedulingError


def _normalise(F: np.ndarray) -> np.ndarray:
    F = np.asarray(F, dtype=float)
    if F.ndim != 2 or len(F) == 0:
        raise SchedulingError("selection needs a non-empty front [points, objectives]")
    lo, hi = F.min(axis=0), F.max(axis=0)
    return (F - lo) / np.where(hi > lo, hi - lo, 1.0)


def by_weights(F: np.ndarray, weights) -> int:
    w = np.asarray(weights, dtype=float)
    F = np.asarray(F, dtype=float)
    if w.shape != (F.shape[1],) or np.any(w < 0) or w.sum() <= 0:
        raise SchedulingError(f"weights must be {F.shape[1]} non-negative numbers, not all 0; got {list(w)}")
    return int(np.argmin(_normalise(F) @ (w / w.sum())))


def knee(F: np.ndarray) -> int:
    N = _normalise(F)
    if len(N) <= 2:
        return int(np.argmin(np.linalg.norm(N, axis=1)))
    extremes = N[np.argmin(N, axis=0)]  # [M, M], row m: the point best in objective m
    try:
        if np.linalg.matrix_rank(extremes) < N.shape[1]:
            raise np.linalg.LinAlgError
        a = np.linalg.solve(extremes, np.ones(N.shape[1]))  # hyperplane a . f = 1
        below = (1.0 - N @ a) / np.linalg.norm(a)
        return int(np.argmax(below))
    except np.linalg.LinAlgError:
        return int(np.argmin(np.linalg.norm(N, axis=1)))
