"""Quality indicators of fronts: normalised hypervolume and IGD+ against the union of fronts.

For one instance, the fronts of all algorithms and seeds are pooled; the union's
non-dominated feasible set is the reference front, its ideal and nadir points span the
box. Hypervolume (pymoo's ``HV``, computed exactly by moocore) uses the reference point
``1.1 x nadir`` in raw units (all objectives are >= 0) and is divided by the volume of the
box [ideal, 1.1 x nadir], so it lies in [0, 1]. IGD+ (Ishibuchi et al. 2015, pymoo's
``IGDPlus``) is computed on objectives normalised by (f - ideal) / (nadir - ideal).
Only feasible points count; a front with none scores hypervolume 0 and IGD+ infinity.
"""

from __future__ import annotations

import numpy as np

from ground.scheduling.archive import nondominated
from ground.scheduling.errors import SchedulingError

REF_FACTOR = 1.1


def feasible_front(F: np.ndarray, CV: np.ndarray) -> np.ndarray:
    F = np.asarray(F, dtype=float)
    ok = np.asarray(CV) <= 1e-9
    F = F[ok]
    return F[nondominated(F, np.zeros(len(F)))] if len(F) else F


def reference_front(fronts: list[np.ndarray]) -> np.ndarray:
    """Non-dominated set of the union of (feasible) fronts."""
    union = np.vstack([f for f in fronts if len(f)])
    return union[nondominated(union, np.zeros(len(union)))]


def normalised_hypervolume(F: np.ndarray, ideal: np.ndarray, nadir: np.ndarray) -> float:
    """Hypervolume of ``F`` w.r.t. ``1.1 x nadir``, over the volume of [ideal, 1.1 x nadir]."""
    from pymoo.indicators.hv import HV

    ideal, nadir = np.asarray(ideal, dtype=float), np.asarray(nadir, dtype=float)
    if np.any(nadir < 0):
        raise SchedulingError("hypervolume: objectives must be >= 0 for a 1.1 x nadir reference point")
    ref = REF_FACTOR * nadir
    box = np.prod(ref - ideal)
    if len(F) == 0 or box <= 0:
        return 0.0
    F = np.asarray(F, dtype=float)
    inside = np.all(F < ref, axis=1)
    if not inside.any():
        return 0.0
    return float(HV(ref_point=ref)(F[inside]) / box)


def igd_plus(F: np.ndarray, reference: np.ndarray, ideal: np.ndarray, nadir: np.ndarray) -> float:
    from pymoo.indicators.igd_plus import IGDPlus

    if len(F) == 0:
        return float("inf")
    span = np.where(nadir - ideal > 0, nadir - ideal, 1.0)
    norm = lambda A: (np.asarray(A, dtype=float) - ideal) / span  # noqa: E731
    return float(IGDPlus(norm(reference))(norm(F)))
