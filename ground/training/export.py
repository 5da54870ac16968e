"""Export a trained Q-network to ONNX with its model card (``python -m ground export``).

The command exports a training run's checkpoint (``model.pt``, the best evaluation, or
``final.pt``) written by ``ground.training.dqn`` or ``ground.training.federated``: the
observation spec and action names from the checkpoint, the run's reference observations
for the parity check, through ``ground.training.onnx_export.export_module`` (ONNX with a
symbolic batch, ``onnx.checker`` full check, onnxruntime == torch within 1e-5 at batch 1
and 8, the card with the file's SHA-256).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ground.training.onnx_export import export_module, export_parser, load_checkpoint, parse_export_args, read_summary, report
from models.cards import ModelCard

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
    from models.networks import build_network
    from models.observation import MOVES_4, MOVES_8, PAPER2_MOVES, SPECS

    checkpoint = Path(checkpoint)
    data = load_checkpoint(checkpoint, "train")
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
    summary = read_summary(run_dir)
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
    parser = export_parser(
        "python -m ground export",
        "Export a trained Q-network checkpoint to ONNX with its JSON model card: onnx.checker full check, "
        "onnxruntime == torch within 1e-5 at batch 1 and 8 on reference observations stored in the card, "
        "SHA-256 of the file, observation spec, training command and seed, metrics.",
        checkpoint_help="model.pt (best evaluation) or final.pt from a run folder of `ground train` / `ground federated`",
        out_help="the .onnx to write, e.g. models/onnx/pdqn_general.onnx",
    )
    args = parse_export_args(parser, argv)
    report(export_checkpoint(args.checkpoint, args.out, args.name), args.out)
    return 0
