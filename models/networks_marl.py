"""Torch networks of MADDPG and independent DDPG (imported by training code only).

A second torch module of ``models`` (listed in ``tests/test_project_rules.py``'s
``TORCH_ALLOWED_IN_MODELS``); the agent never imports it, it runs the exported actor
through ``models.onnx_actor``.

``EnsembleMLP`` holds M independent MLPs with stacked weights and evaluates them in one
batched matrix product (``torch.baddbmm``): "a critic per agent" costs about as much as
one critic. ``DeterministicActor`` is one plain MLP with a tanh output, the module that is
exported to ONNX (``EnsembleMLP.member(k)`` copies member k into one).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, cast

import math

import torch
from torch import nn


class EnsembleLinear(nn.Module):
    """M linear layers applied to ``x [M, B, in]`` -> ``[M, B, out]``; nn.Linear's initialisation."""

    def __init__(self, members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(members, 1, out_features))
        bound = 1.0 / math.sqrt(in_features)
        nn.init.uniform_(self.weight, -bound, bound)  # nn.Linear: kaiming_uniform(a=sqrt(5)) == U(-1/sqrt(in), 1/sqrt(in))
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleMLP(nn.Module):
    """M MLPs ``in -> hidden... -> out`` (ReLU), optional tanh on the output."""

    def __init__(self, members: int, in_dim: int, out_dim: int, hidden: tuple[int, ...] = (64, 64), tanh_output: bool = False) -> None:
        super().__init__()
        self.members, self.in_dim, self.out_dim = members, in_dim, out_dim
        self.hidden = tuple(int(h) for h in hidden)
        self.tanh_output = tanh_output
        widths = [in_dim, *self.hidden, out_dim]
        self.layers = nn.ModuleList(EnsembleLinear(members, a, b) for a, b in zip(widths, widths[1:]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return torch.tanh(x) if self.tanh_output else x

    def member(self, k: int) -> "DeterministicActor":
        """Member ``k`` as a plain MLP (same numbers), for export."""
        net = DeterministicActor(self.in_dim, self.out_dim, self.hidden, tanh_output=self.tanh_output)
        with torch.no_grad():
            layers = cast(Iterable[EnsembleLinear], self.layers)  # a ModuleList iterates as plain Modules
            for layer, linear in zip(layers, [m for m in net.net if isinstance(m, nn.Linear)]):
                linear.weight.copy_(layer.weight[k].T)
                linear.bias.copy_(layer.bias[k, 0])
        return net

    def architecture(self) -> dict[str, Any]:
        return {"class": "EnsembleMLP", "members": self.members, "in_dim": self.in_dim, "out_dim": self.out_dim,
                "hidden": list(self.hidden), "tanh_output": self.tanh_output}


class DeterministicActor(nn.Module):
    """mu(o): observation ``[B, obs_dim]`` -> action ``[B, act_dim]`` in [-1, 1] (tanh)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...] = (64, 64), tanh_output: bool = True) -> None:
        super().__init__()
        self.obs_dim, self.act_dim, self.hidden = obs_dim, act_dim, tuple(hidden)
        layers: list[nn.Module] = []
        width = obs_dim
        for h in self.hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, act_dim))
        if tanh_output:
            layers.append(nn.Tanh())
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return cast(torch.Tensor, self.net(obs))


def build_marl_network(architecture: dict[str, Any]) -> nn.Module:
    from models.errors import ArchitectureError

    if architecture.get("class") != "EnsembleMLP":
        raise ArchitectureError(f"unknown network class {architecture.get('class')!r} in architecture {architecture}")
    return EnsembleMLP(int(architecture["members"]), int(architecture["in_dim"]), int(architecture["out_dim"]),
                       tuple(architecture["hidden"]), bool(architecture["tanh_output"]))
