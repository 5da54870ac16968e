"""Torch-free runtime of the obstacle detector (ViT or CNN): camera frame -> sectors and distance.

The input layout is the ``camera-rgb`` v1 spec: the twin's (and the e-puck's) 52 x 39 RGB
frame, ``rgb.astype(float32).reshape(-1) / 255`` (row-major H x W x 3 from the top-left
pixel). ``preprocess`` builds it; the trainer calls the same function, so training and the
robot feed identical numbers, and ``OnnxDetector.load`` refuses a model whose card names
another spec (besides every check of ``models.onnx_policy.OnnxModel.load``).

Outputs: ``sector_logits`` [B, 3] (left, centre, right: an obstacle within 0.5 m; sigmoid)
and ``distance_logits`` [B, 5] (nearest obstacle within the field of view in the bins
<10 cm, 10-20 cm, 20-30 cm, 30-50 cm, none within 0.5 m; softmax). The label
definitions are these constants; the dataset renderer (``twin/vit_dataset.py``) imports
them from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from models.cards import ModelCard, ModelError
from models.constants import EPUCK
from models.observation import ObservationField, ObservationSpec
from models.onnx_policy import OnnxModel

SECTOR_NAMES = ("left", "centre", "right")
DISTANCE_BIN_EDGES_M = (0.1, 0.2, 0.3, 0.5)
DISTANCE_BIN_NAMES = ("<10cm", "10-20cm", "20-30cm", "30-50cm", "none")
DETECTION_RANGE_M = 0.5
OUTPUT_NAMES = ["sector_logits", "distance_logits"]


def camera_spec(width_px: int = EPUCK.camera_width_px, height_px: int = EPUCK.camera_height_px) -> ObservationSpec:
    return ObservationSpec(
        "camera-rgb", 1,
        (ObservationField("rgb", width_px * height_px * 3, f"{height_px}x{width_px}x3 RGB / 255, row-major from the top-left"),),
        (("width_px", width_px), ("height_px", height_px), ("fov_rad", EPUCK.camera_fov_rad), ("scale", "1/255"),
         ("sectors", "left, centre, right: 3 equal parts of the horizontal field of view"),
         ("detection_range_m", DETECTION_RANGE_M), ("distance_bin_edges_m", list(DISTANCE_BIN_EDGES_M))),
    )


CAMERA_RGB_V1 = camera_spec()


def preprocess(rgb: np.ndarray, spec: ObservationSpec = CAMERA_RGB_V1) -> np.ndarray:
    """uint8 frames ``[H, W, 3]`` or ``[N, H, W, 3]`` -> float32 ``[N, H*W*3]`` in [0, 1]."""
    x = np.asarray(rgb)
    h, w = int(spec.param("height_px")), int(spec.param("width_px"))
    if x.ndim == 3:
        x = x[None]
    if x.ndim != 4 or x.shape[1:] != (h, w, 3):
        raise ModelError("camera frame", f"expected [{h}, {w}, 3] RGB (or a batch of them), got shape {list(np.shape(rgb))}")
    return (x.reshape(len(x), -1).astype(np.float32)) / np.float32(255.0)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return cast(np.ndarray, 1.0 / (1.0 + np.exp(-x)))


def _softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max(axis=-1, keepdims=True))
    return cast(np.ndarray, e / e.sum(axis=-1, keepdims=True))


@dataclass(frozen=True)
class Detection:
    sector_prob: tuple[float, float, float]  # left, centre, right
    sectors: tuple[bool, bool, bool]  # probability >= threshold
    distance_bin: int
    distance_prob: tuple[float, ...]

    @property
    def nearest_range_m(self) -> tuple[float, float]:
        """The (low, high) bounds [m] of the predicted nearest-obstacle bin (high = inf for "none")."""
        edges = (0.0, *DISTANCE_BIN_EDGES_M, float("inf"))
        return edges[self.distance_bin], edges[self.distance_bin + 1]

    @property
    def any(self) -> bool:
        return any(self.sectors)


class OnnxDetector(OnnxModel):
    """A checked detector session; ``detect(rgb)`` for one frame, ``predict(batch)`` for many."""

    def __init__(self, path: Path, card: ModelCard, session: Any) -> None:
        super().__init__(path, card, session)
        if self.output_names != OUTPUT_NAMES or len(self.input_names) != 1:
            raise ModelError(path, f"a detector has one input and outputs {OUTPUT_NAMES}, card lists "
                                   f"{self.input_names} -> {self.output_names}")
        if card.outputs[0].shape[-1] != len(SECTOR_NAMES) or card.outputs[1].shape[-1] != len(DISTANCE_BIN_NAMES):
            raise ModelError(path, f"outputs {[list(t.shape) for t in card.outputs]} are not [batch, 3] and [batch, 5]")
        self._input = self.input_names[0]

    @classmethod
    def load(cls, path: str | Path, expected_spec: Any = CAMERA_RGB_V1, card_path: str | Path | None = None) -> "OnnxDetector":
        return super().load(path, expected_spec=expected_spec, card_path=card_path)

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Preprocessed frames ``[N, H*W*3]`` -> (sector probabilities [N, 3], distance-bin probabilities [N, 5])."""
        sector_logits, distance_logits = self.session.run(OUTPUT_NAMES, {self._input: np.asarray(x, dtype=np.float32)})
        return _sigmoid(sector_logits), _softmax(distance_logits)

    def detect(self, rgb: np.ndarray, threshold: float = 0.5) -> Detection:
        """One uint8 camera frame [H, W, 3] -> a ``Detection``."""
        sector, distance = self.predict(preprocess(rgb))
        return Detection(tuple(float(v) for v in sector[0]), tuple(bool(v >= threshold) for v in sector[0]),  # type: ignore[arg-type]
                         int(np.argmax(distance[0])), tuple(float(v) for v in distance[0]))
