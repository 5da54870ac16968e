"""Model cards: the JSON file that travels with every shipped ``.onnx``.

``models/onnx/NAME.onnx`` has ``models/onnx/NAME.json`` next to it. The card says what
the file is (SHA-256 and size, input and output names, shapes and dtypes), what it
expects (the observation spec's name, version and hash, the action names), where it came
from (the training command and seed, library versions) and how good it is (metrics),
and holds reference inputs with the outputs torch gave for them, so anyone can check an
ONNX runtime against the original. The format is generic: any exported torch module
(Q-networks now, the MADDPG actor and the ViT later) has the same kind of card.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from models.errors import ModelsError

CARD_FORMAT = "epuck-fleet-model-card/1"


class ModelError(ModelsError):
    """A model file or its card is missing, damaged or does not fit what the caller expects.

    ``path`` is the offending file, ``reason`` what is wrong with it.
    """

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


@dataclass(frozen=True)
class TensorInfo:
    name: str
    shape: tuple[int | str, ...]  # a string is a symbolic dimension such as "batch"
    dtype: str  # numpy dtype name, e.g. "float32"

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str) -> "TensorInfo":
        try:
            return cls(str(data["name"]), tuple(data["shape"]), str(data["dtype"]))
        except (KeyError, TypeError) as error:
            raise ModelError(where, f"tensor entry {data!r} needs name, shape and dtype ({error})") from None


@dataclass
class ModelCard:
    model: str
    file: str
    sha256: str
    size_bytes: int
    inputs: list[TensorInfo]
    outputs: list[TensorInfo]
    observation_spec: dict[str, Any] | None = None  # {name, version, hash, size, ...} or None
    action_names: list[str] | None = None
    training: dict[str, Any] = field(default_factory=dict)  # command, seed, algo, config...
    metrics: dict[str, Any] = field(default_factory=dict)
    reference: dict[str, Any] = field(default_factory=dict)  # {"inputs": {name: nested}, "outputs": {...}, "atol": float}
    exported: dict[str, Any] = field(default_factory=dict)  # tool versions, opset, time
    notes: list[str] = field(default_factory=list)
    format: str = CARD_FORMAT

    def to_json(self) -> str:
        data = asdict(self)
        data["inputs"] = [asdict(t) | {"shape": list(t.shape)} for t in self.inputs]
        data["outputs"] = [asdict(t) | {"shape": list(t.shape)} for t in self.outputs]
        return json.dumps(data, indent=1, sort_keys=False) + "\n"

    def write(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json())

    @classmethod
    def read(cls, path: str | Path) -> "ModelCard":
        path = Path(path)
        if not path.exists():
            raise ModelError(path, "model card is missing (every .onnx needs its .json card next to it)")
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise ModelError(path, f"model card is not valid JSON ({error})") from None
        if not isinstance(data, dict):
            raise ModelError(path, "model card must be a JSON object")
        if data.get("format") != CARD_FORMAT:
            raise ModelError(path, f"card format is {data.get('format')!r}, this runtime reads {CARD_FORMAT!r}")
        for key in ("model", "file", "sha256", "size_bytes", "inputs", "outputs"):
            if key not in data:
                raise ModelError(path, f"model card lacks the field {key!r}")
        try:
            return cls(
                model=str(data["model"]), file=str(data["file"]), sha256=str(data["sha256"]),
                size_bytes=int(data["size_bytes"]),
                inputs=[TensorInfo.from_dict(t, str(path)) for t in data["inputs"]],
                outputs=[TensorInfo.from_dict(t, str(path)) for t in data["outputs"]],
                observation_spec=data.get("observation_spec"), action_names=data.get("action_names"),
                training=data.get("training", {}), metrics=data.get("metrics", {}),
                reference=data.get("reference", {}), exported=data.get("exported", {}),
                notes=list(data.get("notes", [])), format=data["format"],
            )
        except (TypeError, ValueError) as error:
            raise ModelError(path, f"model card has a field of the wrong type ({error})") from None


def card_path_for(model_path: str | Path) -> Path:
    return Path(model_path).with_suffix(".json")


def sha256_file(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def spec_summary(spec: Any) -> dict[str, Any]:
    """The card's view of an observation spec (``ObservationSpec`` or its ``to_dict()``)."""
    data = spec.to_dict() if hasattr(spec, "to_dict") else dict(spec)
    return {k: data[k] for k in ("name", "version", "hash", "size", "fields", "params") if k in data}
