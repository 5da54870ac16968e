"""The detector trainer: ViT structure, F1, augmentation labels, tiny end-to-end runs of ViT and CNN."""

import csv
import json

import numpy as np
import pytest
import torch

from ground.training.vit import Config, augment_batch, build_model, f1_scores, load_split, metrics_of, predict_torch, train
from models.errors import ConfigError
from models.networks_vision import TinyCNN, ViTDetector
from models.onnx_detector import CAMERA_RGB_V1, preprocess
from twin.vit_dataset import write_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("vit_data")
    counts = write_dataset(root, 4, 1, 1, 10, seed=0, progress=False)
    assert counts == {"train": 40, "val": 10, "test": 10}
    return root


def test_vit_has_patches_class_token_positions_and_pre_norm_blocks():
    vit = ViTDetector(dim=32, depth=2, heads=4, mlp_dim=64)
    assert vit.patch_embed.kernel_size == (13, 4) and vit.patch_embed.stride == (13, 4)
    assert vit.cls_token.shape == (1, 1, 32) and vit.pos_embed.shape == (1, 3 * 13 + 1, 32)
    assert len(vit.blocks) == 2 and isinstance(vit.blocks[0].norm1, torch.nn.LayerNorm)
    sectors, distance = vit(torch.rand(3, CAMERA_RGB_V1.size))
    assert sectors.shape == (3, 3) and distance.shape == (3, 5)
    # the class token's output depends on every patch (global attention): change one patch, the head moves
    x = torch.rand(1, CAMERA_RGB_V1.size)
    y = x.clone().reshape(1, 39, 52, 3)
    y[0, 26:39, 48:52] = 1.0 - y[0, 26:39, 48:52]  # the bottom-right patch only
    assert not torch.allclose(vit(x)[0], vit(y.reshape(1, -1))[0])


def test_f1_scores():
    truth = np.array([[1, 0], [1, 0], [0, 0], [0, 1]])
    pred = np.array([[1, 0], [0, 0], [1, 0], [0, 1]])
    np.testing.assert_allclose(f1_scores(truth, pred), [0.5, 1.0])  # tp 1, fp 1, fn 1 -> 2/4


def test_mirror_augmentation_swaps_left_and_right_labels():
    rng = np.random.default_rng(0)
    x = torch.zeros(64, 39, 52, 3)
    x[:, :, :10, :] = 1.0  # something bright on the left
    sectors = torch.tensor([[1.0, 0.0, 0.0]]).repeat(64, 1)
    xa, sa = augment_batch(x, sectors, rng)
    flipped = sa[:, 2] == 1
    assert 0 < flipped.sum() < 64 and torch.all(sa[flipped, 0] == 0)
    assert torch.all(xa[flipped][:, :, -10:].sum((1, 2, 3)) > 0) and torch.all(xa[flipped][:, :, :10].sum((1, 2, 3)) == 0)


def _loss(net, split: dict, distance_weight: float) -> float:
    """The trainer's loss (sector BCE + weight x distance-bin CE) over a whole split, without augmentation."""
    functional = torch.nn.functional
    net.eval()
    with torch.no_grad():
        sectors, distance = net(torch.as_tensor(preprocess(split["images"])))
        bce = functional.binary_cross_entropy_with_logits(sectors, torch.as_tensor(split["sectors"], dtype=torch.float32))
        ce = functional.cross_entropy(distance, torch.as_tensor(split["distance_bin"], dtype=torch.long))
        return float(bce + distance_weight * ce)


@pytest.mark.parametrize("model", ["vit", "cnn"])
def test_tiny_training_runs_end_to_end(dataset, tmp_path, model):
    config = Config(model=model, data_dir=str(dataset), epochs=2, batch_size=16, vit_dim=16, vit_depth=1, vit_heads=2,
                    vit_mlp_dim=32, out_dir=str(tmp_path), progress=False)
    torch.manual_seed(config.seed)
    untrained = build_model(config)  # the trainer's network before its first step
    summary = train(config, command="test")
    run = tmp_path / f"{model}_seed1"
    for name in ("config.json", "epochs.csv", "summary.json", "curves.png", "confusion.png", "model.pt", "reference_frames.npy"):
        assert (run / name).stat().st_size > 0, name
    test = json.loads((run / "summary.json").read_text())["test"]
    assert test["frames"] == 10
    with (run / "epochs.csv").open() as f:
        epochs = list(csv.DictReader(f))
    assert [int(row["epoch"]) for row in epochs] == [1, 2]
    val_f1 = [float(row["val_sector_macro_f1"]) for row in epochs]
    assert summary["best_val"]["epoch"] == 1 + val_f1.index(max(val_f1))  # model.pt is the best validation epoch
    checkpoint = torch.load(run / "model.pt", weights_only=False)
    assert checkpoint["input_spec"]["hash"] == CAMERA_RGB_V1.hash and checkpoint["metrics"]["test"] == test
    # the checkpoint is the network that was tested: reloaded, it scores the test split the same
    net = build_model(config)
    net.load_state_dict(checkpoint["state_dict"])
    test_set = load_split(dataset, "test")
    assert metrics_of(*predict_torch(net, test_set["images"]), test_set["sectors"], test_set["distance_bin"]) == pytest.approx(test)
    # four optimiser steps lower the loss on the frames they saw (measured for seeds 1-3: ViT by 13-20 %,
    # the CNN, slower to start, by 0.4-2.4 %); a broken step or a label mix-up does not
    train_set = load_split(dataset, "train")
    before, after = _loss(untrained, train_set, config.distance_weight), _loss(net, train_set, config.distance_weight)
    assert after < (0.9 if model == "vit" else 1.0) * before, (before, after)


def test_cnn_baseline_is_small():
    assert sum(p.numel() for p in TinyCNN().parameters()) < 150_000


def test_missing_dataset_and_bad_model_raise(tmp_path, dataset):
    with pytest.raises(ConfigError, match="vit-dataset"):
        load_split(tmp_path, "train")
    with pytest.raises(ConfigError, match="model"):
        train(Config(model="resnet", data_dir=str(dataset), progress=False, out_dir=str(tmp_path)))
