"""Export torch modules to ONNX with a model card (``python -m ground export``).

``export_module`` is generic: any torch module, named example inputs, output names and
card metadata. It exports with a symbolic batch dimension, runs ``onnx.checker`` with the
full check (shape inference included), compares onnxruntime with eager torch on the
reference inputs at batch 1 and batch 8 (within ``atol``, default 1e-5), stores those
inputs and torch's outputs in the card, and writes the file's SHA-256 and size into the
card last. The later MADDPG actor and ViT exports go through the same function.

The command exports a training run's checkpoint (``model.pt``, the best evaluation, or
``final.pt``) written by ``ground.training.dqn`` or ``ground.training.federated``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
from pathlib import Path
from typing import Any

import numpy as np

from models.cards import ModelCard, ModelError, TensorInfo, card_path_for, sha256_file, spec_summary
from ground.errors import GroundError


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
    return card


# ----------------------------------------------------------------------------- the command

SPEC_NOTES = {
    "egocentric-grid": [
        "Observation includes a cost-to-go patch from the static map's 8-connected distance field "
        "(models.observation.cost_to_go_m), plus static and moving occupancy patches, goal features and the previous move.",
        "Actions: 8 compass moves and stay; the agent must not command a move into a blocked cell (the env counts it a collision).",
    ],
    "paper2-xy": ["Observation: the robot's (x, y) cell scaled to [0, 1] on the greenhouse grid; actions up, down, left, right."],
}


def export_checkpoint(checkpoint: str | Path, out: str | Path, name: str | None = None) -> ModelCard:
    """Export a trainer checkpoint (``model.pt``/``final.pt``) to ``out`` (a ``.onnx`` path)."""
    import torch

    from models.networks import build_network
    from models.observation import MOVES_4, MOVES_8, PAPER2_MOVES, SPECS

    checkpoint = Path(checkpoint)
    if not checkpoint.exists():
        raise ModelError(checkpoint, "checkpoint is missing (train first: python -m ground train ...)")
    data = torch.load(checkpoint, map_location="cpu", weights_only=False)
    net = build_network(data["architecture"])
    net.load_state_dict(data["state_dict"])
    spec_dict = data.get("obs_spec")
    spec = None
    actions = None
    if spec_dict:
        spec = SPECS.get((spec_dict["name"], spec_dict["version"]))
        if spec is None or spec.hash != spec_dict["hash"]:
            from models.observation import ObservationField, ObservationSpec

            spec = ObservationSpec(spec_dict["name"], spec_dict["version"],
                                   tuple(ObservationField(n, s, "") for n, s in spec_dict["fields"]),
                                   tuple(spec_dict["params"].items()))
        if spec.name == "paper2-xy":
            actions = list(PAPER2_MOVES)
        else:
            actions = list(MOVES_8 if spec.param("moves") == 8 else MOVES_4)
    run_dir = checkpoint.parent
    ref_file = run_dir / "reference_obs.npy"
    if ref_file.exists():
        example = np.load(ref_file).astype(np.float32)
    else:
        example = np.random.default_rng(0).uniform(-1, 1, (8, net.obs_dim)).astype(np.float32)
    summary_file = run_dir / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.exists() else {}
    out = Path(out)
    name = name or out.stem
    training = {"command": data.get("command"), "seed": data.get("seed"), "algo": data.get("algo"),
                "checkpoint": checkpoint.name, "checkpoint_metrics": data.get("metrics"), "config": data.get("config"),
                "export_command": f"python -m ground export --checkpoint {checkpoint} --out {out}"}
    metrics = {k: summary[k] for k in ("final_eval", "best_eval", "steps_to_threshold", "global_steps", "episodes",
                                       "wall_s", "test") if k in summary}
    return export_module(net, {"obs": example}, ["q_values"], out, model_name=name, observation_spec=spec,
                         action_names=actions, training=training, metrics=metrics,
                         notes=SPEC_NOTES.get(spec.name, []) if spec else [])


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ground export",
        description="Export a trained Q-network checkpoint to ONNX with its JSON model card: onnx.checker full check, "
                    "onnxruntime == torch within 1e-5 at batch 1 and 8 on reference observations stored in the card, "
                    "SHA-256 of the file, observation spec, training command and seed, metrics.",
    )
    parser.add_argument("--checkpoint", required=True, type=Path,
                        help="model.pt (best evaluation) or final.pt from a run folder of `ground train` / `ground federated`")
    parser.add_argument("--out", required=True, type=Path, help="the .onnx to write, e.g. models/onnx/pdqn_general.onnx")
    parser.add_argument("--name", help="model name in the card (default: the file's stem)")
    args = parser.parse_args(argv)
    if args.out.suffix != ".onnx":
        parser.error(f"--out must end in .onnx, got {args.out}")
    card = export_checkpoint(args.checkpoint, args.out, args.name)
    print(f"wrote {args.out} ({card.size_bytes} bytes, sha256 {card.sha256[:16]}...) and {card_path_for(args.out)}; "
          f"torch/onnxruntime max |diff| {card.reference['max_abs_diff_at_export']:.2e}")
    return 0
