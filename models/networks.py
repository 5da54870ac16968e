"""Torch network definitions of the learned planners (imported by training code only).

This is the one module of ``models`` that imports torch: the trainers and the exporter
in ``ground`` build these, the agent never does (it runs the exported ONNX files through
``models.onnx_policy``).
"""

from __future__ import annotations

from typing import Any, cast

import torch
from torch import nn


class QNetwork(nn.Module):
    """An MLP from an observation vector to one Q-value per action (ReLU between layers).

    The paper-2 network is ``QNetwork(2, 4, (64, 64))`` (its "MLP 2-64-64-4, ReLU").
    """

    def __init__(self, obs_dim: int, n_actions: int, hidden: tuple[int, ...] = (64, 64)) -> None:
        super().__init__()
        self.obs_dim = obs_dim
        self.n_actions = n_actions
        self.hidden = tuple(int(h) for h in hidden)
        layers: list[nn.Module] = []
        width = obs_dim
        for h in self.hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, n_actions))
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return cast(torch.Tensor, self.net(obs))

    def architecture(self) -> dict[str, Any]:
        return {"class": "QNetwork", "obs_dim": self.obs_dim, "n_actions": self.n_actions, "hidden": list(self.hidden)}


def build_network(architecture: dict[str, Any]) -> nn.Module:
    """Rebuild a network from its ``architecture()`` dict (for checkpoints and export)."""
    kind = architecture.get("class")
    if kind == "QNetwork":
        return QNetwork(int(architecture["obs_dim"]), int(architecture["n_actions"]), tuple(architecture["hidden"]))
    from models.errors import ArchitectureError

    raise ArchitectureError(f"unknown network class {kind!r} in architecture {architecture}")
