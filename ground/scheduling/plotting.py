"""A Pareto-front plot: every pair of objectives, the chosen schedule marked (PNG)."""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import numpy as np

from ground.scheduling.decoder import OBJECTIVES


def plot_front(F: np.ndarray, chosen: int | None, path: str | Path, title: str = "",
               others: dict[str, np.ndarray] | None = None) -> Path:
    """Scatter the front on each objective pair; ``others`` adds fronts of other algorithms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    F = np.asarray(F, dtype=float)
    pairs = list(combinations(range(F.shape[1]), 2))
    fig, axes = plt.subplots(2, 3, figsize=(12, 7))
    for ax, (i, j) in zip(axes.ravel(), pairs):
        for name, G in (others or {}).items():
            G = np.asarray(G, dtype=float)
            if len(G):
                ax.scatter(G[:, i], G[:, j], s=10, alpha=0.5, label=name)
        ax.scatter(F[:, i], F[:, j], s=18, color="tab:blue", label="front")
        if chosen is not None:
            ax.scatter(F[chosen, i], F[chosen, j], s=120, marker="*", color="tab:red", label="chosen", zorder=3)
        ax.set_xlabel(OBJECTIVES[i])
        ax.set_ylabel(OBJECTIVES[j])
    axes.ravel()[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
