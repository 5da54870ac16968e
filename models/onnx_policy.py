"""Torch-free ONNX runtime for shipped models: load, check against the card, run.

``OnnxModel.load(path, expected_spec=...)`` refuses, with a ``ModelError`` naming the
file and what is wrong, a model that is

* missing, or empty;
* a Git LFS pointer instead of the model (``git lfs pull`` was not run);
* missing its card, or with a card that is not valid;
* truncated (fewer bytes than the card says), or otherwise changed (SHA-256 differs);
* not a valid ONNX protobuf (onnxruntime's ``INVALID_PROTOBUF``) or otherwise not loadable;
* different from its card in input/output names, dtypes or shapes;
* trained on a different observation spec (name, version or hash) than the one the
  caller builds.

``OnnxQPolicy`` adds the planner's view: Q-values per move and the greedy move. Sessions
run on one thread with sequential execution, which is the fastest for these small MLPs
and leaves the robot computer's other cores alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Self

import numpy as np

from models.cards import ModelCard, ModelError, card_path_for, sha256_file

LFS_POINTER_PREFIX = b"version https://git-lfs.github.com/spec/"
SHIPPED_DIR = Path(__file__).resolve().parent / "onnx"


def shipped_model(name: str) -> Path:
    """Path of a shipped model ``models/onnx/NAME.onnx`` (not checked here; ``load`` checks)."""
    return SHIPPED_DIR / f"{name}.onnx"


def _dtype_name(ort_type: str) -> str:
    # onnxruntime reports "tensor(float)" etc.
    table = {"tensor(float)": "float32", "tensor(double)": "float64", "tensor(int64)": "int64",
             "tensor(int32)": "int32", "tensor(uint8)": "uint8", "tensor(bool)": "bool"}
    return table.get(ort_type, ort_type)


def _shape(ort_shape: list[Any]) -> tuple[int | str, ...]:
    return tuple(d if isinstance(d, int) else "batch" for d in ort_shape)


class OnnxModel:
    """A checked onnxruntime session with its card."""

    def __init__(self, path: Path, card: ModelCard, session: Any) -> None:
        self.path = path
        self.card = card
        self.session = session
        self.input_names = [t.name for t in card.inputs]
        self.output_names = [t.name for t in card.outputs]

    @classmethod
    def load(cls, path: str | Path, expected_spec: Any = None, card_path: str | Path | None = None) -> Self:
        import onnxruntime as ort

        path = Path(path)
        if not path.exists():
            raise ModelError(path, "model file is missing")
        data = path.read_bytes()
        if not data:
            raise ModelError(path, "model file is empty (0 bytes)")
        if data.startswith(LFS_POINTER_PREFIX):
            raise ModelError(path, f"is a Git LFS pointer ({len(data)} bytes), not the model: run `git lfs pull`")
        card_file = Path(card_path) if card_path else card_path_for(path)
        card = ModelCard.read(card_file)
        if len(data) < card.size_bytes:
            raise ModelError(path, f"truncated: {len(data)} bytes, its card {card_file.name} says {card.size_bytes}")
        digest = sha256_file(path)
        if len(data) != card.size_bytes or digest != card.sha256:
            raise ModelError(path, f"corrupted or replaced: {len(data)} bytes with sha256 {digest[:16]}..., "
                                   f"its card {card_file.name} says {card.size_bytes} bytes with sha256 {card.sha256[:16]}...")
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.log_severity_level = 3
        try:
            session = ort.InferenceSession(data, sess_options=options, providers=["CPUExecutionProvider"])
        except Exception as error:  # onnxruntime raises its own exception classes
            text = str(error)
            if "INVALID_PROTOBUF" in text or "Protobuf parsing failed" in text:
                raise ModelError(path, "not a valid ONNX protobuf (onnxruntime: INVALID_PROTOBUF)") from None
            raise ModelError(path, f"onnxruntime cannot load it: {text.splitlines()[0] if text else type(error).__name__}") from None
        cls._check_io(path, card, session)
        if expected_spec is not None:
            cls._check_spec(path, card_file, card, expected_spec)
        return cls(path, card, session)

    @staticmethod
    def _check_io(path: Path, card: ModelCard, session: Any) -> None:
        for kind, actual, declared in (("input", session.get_inputs(), card.inputs), ("output", session.get_outputs(), card.outputs)):
            got = [(a.name, _dtype_name(a.type), len(a.shape)) for a in actual]
            want = [(t.name, t.dtype, len(t.shape)) for t in declared]
            if got != want:
                raise ModelError(path, f"{kind}s {got} do not match its card's {want}")
            for a, t in zip(actual, declared):
                for dim_file, dim_card in zip(a.shape, t.shape):
                    if isinstance(dim_file, int) and isinstance(dim_card, int) and dim_file != dim_card:
                        raise ModelError(path, f"{kind} {a.name} has shape {list(a.shape)}, its card says {list(t.shape)}")

    @staticmethod
    def _check_spec(path: Path, card_file: Path, card: ModelCard, spec: Any) -> None:
        declared = card.observation_spec
        if not declared:
            raise ModelError(card_file, f"card declares no observation spec; the runtime builds {spec.name} v{spec.version}")
        want = (spec.name, spec.version, spec.hash)
        got = (declared.get("name"), declared.get("version"), declared.get("hash"))
        if got != want:
            raise ModelError(path, f"trained on observation spec {got[0]} v{got[1]} (hash {got[2]}), "
                                   f"but the runtime builds {want[0]} v{want[1]} (hash {want[2]})")
        width = card.inputs[0].shape[-1] if card.inputs else None
        if isinstance(width, int) and width != spec.size:
            raise ModelError(path, f"input width {width} differs from the spec's size {spec.size}")

    def run(self, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        outputs = self.session.run(self.output_names, inputs)
        return dict(zip(self.output_names, outputs))

    def verify_reference(self) -> float:
        """Run the card's reference inputs; return the largest deviation from torch's outputs.

        Raises ``ModelError`` when it exceeds the card's tolerance.
        """
        ref = self.card.reference
        if not ref or "inputs" not in ref:
            raise ModelError(card_path_for(self.path), "card holds no reference inputs")
        worst = 0.0
        for batch in ref["inputs"]:
            feeds = {name: np.asarray(v, dtype=np.float32) for name, v in batch["inputs"].items()}
            got = self.run(feeds)
            for name, expected in batch["outputs"].items():
                worst = max(worst, float(np.max(np.abs(got[name] - np.asarray(expected, dtype=np.float32)))))
        if worst > float(ref.get("atol", 1e-5)):
            raise ModelError(self.path, f"outputs differ from the card's reference by {worst:.3g} > atol {ref.get('atol')}")
        return worst


class OnnxQPolicy(OnnxModel):
    """A Q-network: observation vector(s) -> one Q-value per move."""

    def __init__(self, path: Path, card: ModelCard, session: Any) -> None:
        super().__init__(path, card, session)
        if len(self.input_names) != 1 or len(self.output_names) != 1:
            raise ModelError(path, f"a Q-policy has one input and one output, card lists {self.input_names} -> {self.output_names}")
        self._input = self.input_names[0]
        self.obs_dim = card.inputs[0].shape[-1]
        self.n_actions = card.outputs[0].shape[-1]
        self.action_names = card.action_names

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q-values ``[N, n_actions]`` for observations ``[N, obs_dim]`` (or one ``[obs_dim]``)."""
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        out: np.ndarray = self.session.run(None, {self._input: x[None] if single else x})[0]
        return out[0] if single else out

    def act(self, obs: np.ndarray) -> int:
        """The greedy move for one observation."""
        return int(np.argmax(self.q_values(obs)))
