"""Torch-free runtime of the MADDPG actor: coop-local observation -> wheel speeds.

``OnnxActor.load(path)`` runs every check of ``models.onnx_policy.OnnxModel.load`` (file,
LFS pointer, card, size and SHA-256, protobuf, input/output names and shapes) and checks
the card's observation spec against ``coop-local`` v1 (``models.coop_observation``), the
layout the agent builds with ``build_coop_observation``; then it insists on one input of
that width and one output of two actions (left, right wheel speed / max, in [-1, 1]).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from models.cards import ModelCard, ModelError
from models.constants import EPUCK
from models.coop_observation import COOP_V1
from models.onnx_policy import OnnxModel

ACTION_NAMES = ["left_wheel", "right_wheel"]


class OnnxActor(OnnxModel):
    """A deterministic actor mu(o) exported by ``python -m ground export-actor``."""

    def __init__(self, path: Path, card: ModelCard, session: Any) -> None:
        super().__init__(path, card, session)
        if len(self.input_names) != 1 or len(self.output_names) != 1:
            raise ModelError(path, f"an actor has one input and one output, card lists {self.input_names} -> {self.output_names}")
        if card.outputs[0].shape[-1] != 2 or card.action_names != ACTION_NAMES:
            raise ModelError(path, f"an actor outputs the two wheel commands {ACTION_NAMES}; card says shape "
                                   f"{list(card.outputs[0].shape)} with action names {card.action_names}")
        self._input = self.input_names[0]
        self.obs_dim = card.inputs[0].shape[-1]

    @classmethod
    def load(cls, path: str | Path, expected_spec: Any = COOP_V1, card_path: str | Path | None = None) -> "OnnxActor":
        return super().load(path, expected_spec=expected_spec, card_path=card_path)

    def action(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``[N, 2]`` in [-1, 1] for observations ``[N, obs_dim]`` (or ``[2]`` for one ``[obs_dim]``)."""
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        if x.shape[-1] != self.obs_dim:
            raise ModelError(self.path, f"observation has {x.shape[-1]} values, the actor takes {self.obs_dim}")
        out: np.ndarray = self.session.run(None, {self._input: x[None] if single else x})[0]
        return out[0] if single else out

    def wheel_speeds_radps(self, obs: np.ndarray) -> tuple[float, float]:
        """(left, right) wheel speed [rad/s] for one observation, within the e-puck's limit."""
        a = np.clip(self.action(obs), -1.0, 1.0) * EPUCK.max_wheel_speed_radps
        return float(a[0]), float(a[1])
