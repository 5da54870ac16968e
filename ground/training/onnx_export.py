"""The export core of every trained model: ONNX, checked, parity with torch, and its model card.

``export_module`` is generic: any torch module, named example inputs, output names and
card metadata. It exports with a symbolic batch dimension, runs ``onnx.checker`` with the
full check (shape inference included), compares onnxruntime with eager torch on the
reference inputs at batch 1 and batch 8 (within ``atol``, default 1e-5), stores those
inputs and torch's outputs in the card, and writes the file's SHA-256 and size into the
card last. The Q-network (``export.py``), the MADDPG actor and the detector
(``export_coop.py``) exports all go through it.

The rest is what the three export commands share: reading a trainer's checkpoint and its
run's ``summary.json`` (:func:`load_checkpoint`, :func:`read_summary`), and the command
line (``--checkpoint``, ``--out``, ``--name``, ``--log-level``; :func:`export_parser`,
:func:`parse_export_args`) with its one-line result (:func:`report`).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from ground.errors import GroundError
from models import logs
from models.cards import ModelCard, ModelError, TensorInfo, card_path_for, sha256_file, spec_summary

log = logging.getLogger(__name__)


class ExportError(GroundError):
    """An export failed its checks (checker, parity, batch sizes)."""


def _reference_batches(example: dict[str, np.ndarray], sizes: tuple[int, ...]) -> list[dict[str, np.ndarray]]:
    batches = []
    for size in sizes:
        batch = {}
        for name, value in example.items():
            reps = int(np.ceil(size / len(value)))
            batch[name] = np.concatenate([value] * reps)[:size].astype(np.float32)
        batches.append(batch)
    return batches


def export_module(module: Any, example_inputs: dict[str, np.ndarray], output_names: list[str], onnx_path: str | Path,
                  *, model_name: str, observation_spec: Any = None, action_names: list[str] | None = None,
                  training: dict | None = None, metrics: dict | None = None, notes: list[str] | None = None,
                  atol: float = 1e-5, opset: int = 18, exporter: str = "dynamo") -> ModelCard:
    """Export ``module`` to ``onnx_path`` and write its card next to it; returns the card."""
    import onnx
    import onnxruntime as ort
    import torch

    onnx_path = Path(onnx_path)
    onnx_path.parent.mkdir(parents=True, exist_ok=True)
    module = module.eval()
    names = list(example_inputs)
    example = {k: np.asarray(v, dtype=np.float32) for k, v in example_inputs.items()}
    # A batch of 2 or more as the tracing example keeps the batch dimension symbolic.
    trace_args = tuple(torch.as_tensor(_reference_batches(example, (4,))[0][n]) for n in names)
    with torch.no_grad():
        if exporter == "dynamo":  # torch.export-based; one self-contained file (no .onnx.data)
            batch = torch.export.Dim("batch")
            torch.onnx.export(module, trace_args, str(onnx_path), input_names=names, output_names=output_names,
                              dynamo=True, external_data=False, dynamic_shapes=tuple({0: batch} for _ in names),
                              opset_version=opset, verbose=False)
        elif exporter == "legacy":  # TorchScript-based, deprecated since torch 2.9
            dynamic_axes = {n: {0: "batch"} for n in names + output_names}
            torch.onnx.export(module, trace_args, str(onnx_path), input_names=names, output_names=output_names,
                              dynamic_axes=dynamic_axes, opset_version=opset, dynamo=False, do_constant_folding=True)
        else:
            raise ExportError(f"exporter must be 'dynamo' or 'legacy', got {exporter!r}")
    model = onnx.load(str(onnx_path))
    try:
        onnx.checker.check_model(model, full_check=True)
    except onnx.checker.ValidationError as error:
        raise ExportError(f"{onnx_path}: onnx.checker rejected the export: {error}") from None

    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    reference = {"atol": atol, "inputs": []}
    worst = 0.0
    for batch in _reference_batches(example, (1, 8)):
        with torch.no_grad():
            torch_out = module(*[torch.as_tensor(batch[n]) for n in names])
        torch_out = [torch_out] if isinstance(torch_out, torch.Tensor) else list(torch_out)
        ort_out = session.run(output_names, batch)
        for name, t, o in zip(output_names, torch_out, ort_out):
            if o.shape != tuple(t.shape):
                raise ExportError(f"{onnx_path}: output {name} has shape {o.shape} in onnxruntime, {tuple(t.shape)} in torch")
            worst = max(worst, float(np.max(np.abs(o - t.numpy()))))
        reference["inputs"].append({"inputs": {n: batch[n].tolist() for n in names},
                                    "outputs": {n: t.numpy().tolist() for n, t in zip(output_names, torch_out)}})
    if worst > atol:
        raise ExportError(f"{onnx_path}: onnxruntime differs from torch by {worst:.3g} > {atol:g}")
    reference["max_abs_diff_at_export"] = worst

    def info(values: list) -> list[TensorInfo]:
        return [TensorInfo(v.name, tuple(d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim),
                           onnx.helper.tensor_dtype_to_np_dtype(v.type.tensor_type.elem_type).name) for v in values]

    card = ModelCard(
        model=model_name, file=onnx_path.name, sha256=sha256_file(onnx_path), size_bytes=onnx_path.stat().st_size,
        inputs=info(list(model.graph.input)), outputs=info(list(model.graph.output)),
        observation_spec=spec_summary(observation_spec) if observation_spec is not None else None,
        action_names=action_names, training=training or {}, metrics=metrics or {}, reference=reference,
        exported={"torch": torch.__version__, "onnx": onnx.__version__, "onnxruntime": ort.__version__,
                  "opset": opset, "exporter": exporter, "utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                  "checker": "onnx.checker.check_model(full_check=True)"},
        notes=notes or [],
    )
    card.write(card_path_for(onnx_path))
    log.info("%s: onnx.checker passed; onnxruntime == torch within %.2e at batch 1 and 8", onnx_path, worst)
    return card


def load_checkpoint(checkpoint: Path, trainer: str) -> dict[str, Any]:
    """The dict a trainer saved (``model.pt``, ``final.pt``), on the CPU; ``trainer``: the command that writes it."""
    import torch

    if not checkpoint.exists():
        raise ModelError(checkpoint, f"checkpoint is missing (train first: python -m ground {trainer} ...)")
    return torch.load(checkpoint, map_location="cpu", weights_only=False)


def read_summary(run_dir: Path) -> dict:
    """The run's ``summary.json`` ({} when the run folder has none)."""
    path = run_dir / "summary.json"
    return json.loads(path.read_text()) if path.exists() else {}


# ----------------------------------------------------------------------------- the command line


def export_parser(prog: str, description: str, checkpoint_help: str, out_help: str) -> argparse.ArgumentParser:
    """An export command's parser: ``--checkpoint``, ``--out`` (a ``.onnx``), ``--name``; add its own options after."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--checkpoint", required=True, type=Path, help=checkpoint_help)
    parser.add_argument("--out", required=True, type=Path, help=out_help)
    parser.add_argument("--name", help="model name in the card (default: the file's stem)")
    return parser


def parse_export_args(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """Parse with ``--log-level`` (added last) and set logging up; ``--out`` must end in ``.onnx``."""
    logs.add_argument(parser)
    args = parser.parse_args(argv)
    logs.setup(args.log_level)
    if args.out.suffix != ".onnx":
        parser.error(f"--out must end in .onnx, got {args.out}")
    return args


def report(card: ModelCard, out: Path) -> None:
    """The export commands' result line, on stdout."""
    print(f"wrote {out} ({card.size_bytes} bytes, sha256 {card.sha256[:16]}...) and {card_path_for(out)}; "
          f"torch/onnxruntime max |diff| {card.reference['max_abs_diff_at_export']:.2e}")
