"""ONNX export parity, the card, and the runtime's refusal of every kind of bad model."""

import json
import shutil

import numpy as np
import onnx
import pytest
import torch

from ground.training.export import export_checkpoint
from ground.training.onnx_export import export_module
from ground.training.dqn import Config, train
from models.cards import ModelCard, ModelError, card_path_for, sha256_file
from models.networks import QNetwork
from models.observation import EGOCENTRIC_V1, PAPER2_V1
from models.onnx_policy import OnnxQPolicy


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    torch.manual_seed(0)
    net = QNetwork(EGOCENTRIC_V1.size, 9, (32, 32))
    example = np.random.default_rng(0).uniform(-1, 2, (8, EGOCENTRIC_V1.size)).astype(np.float32)
    path = tmp_path_factory.mktemp("onnx") / "q.onnx"
    card = export_module(net, {"obs": example}, ["q_values"], path, model_name="q", observation_spec=EGOCENTRIC_V1,
                         training={"command": "test", "seed": 0})
    return net, path, card, example


def test_export_is_checked_and_equal_to_torch_at_batch_1_and_8(exported):
    net, path, card, example = exported
    onnx.checker.check_model(onnx.load(str(path)), full_check=True)
    assert card.sha256 == sha256_file(path) and card.size_bytes == path.stat().st_size
    assert card.inputs[0].shape == ("batch", EGOCENTRIC_V1.size) and card.outputs[0].dtype == "float32"
    assert card.observation_spec["hash"] == EGOCENTRIC_V1.hash
    assert [len(b["inputs"]["obs"]) for b in card.reference["inputs"]] == [1, 8]
    policy = OnnxQPolicy.load(path, expected_spec=EGOCENTRIC_V1)
    assert policy.verify_reference() <= 1e-5
    for batch in (1, 8):
        with torch.no_grad():
            expected = net(torch.as_tensor(example[:batch])).numpy()
        np.testing.assert_allclose(policy.q_values(example[:batch]), expected, atol=1e-5)
    assert policy.act(example[0]) == int(expected[0].argmax())


def _copy(exported, tmp_path):
    _, path, _, _ = exported
    dst = tmp_path / path.name
    shutil.copy(path, dst)
    shutil.copy(card_path_for(path), card_path_for(dst))
    return dst


def _rewrite_card(dst, **changes):
    card = json.loads(card_path_for(dst).read_text())
    card.update(changes)
    card_path_for(dst).write_text(json.dumps(card))


def test_missing_model(tmp_path):
    with pytest.raises(ModelError, match="model file is missing") as info:
        OnnxQPolicy.load(tmp_path / "nope.onnx")
    assert "nope.onnx" in str(info.value)


def test_missing_card(exported, tmp_path):
    dst = _copy(exported, tmp_path)
    card_path_for(dst).unlink()
    with pytest.raises(ModelError, match="model card is missing"):
        OnnxQPolicy.load(dst)


def test_truncated_model(exported, tmp_path):
    dst = _copy(exported, tmp_path)
    dst.write_bytes(dst.read_bytes()[:1000])
    with pytest.raises(ModelError, match=r"truncated: 1000 bytes") as info:
        OnnxQPolicy.load(dst)
    assert str(dst) in str(info.value)


def test_corrupted_model_changed_bytes(exported, tmp_path):
    dst = _copy(exported, tmp_path)
    data = bytearray(dst.read_bytes())
    data[500:510] = b"\xff" * 10
    dst.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="corrupted or replaced"):
        OnnxQPolicy.load(dst)


def test_corrupted_protobuf_is_reported_as_invalid_protobuf(exported, tmp_path):
    dst = _copy(exported, tmp_path)
    dst.write_bytes(b"\x08\xff\xff\xff" + bytes(range(256)) * 4)
    _rewrite_card(dst, sha256=sha256_file(dst), size_bytes=dst.stat().st_size)  # the card matches the bad file
    with pytest.raises(ModelError, match="INVALID_PROTOBUF"):
        OnnxQPolicy.load(dst)


def test_git_lfs_pointer(exported, tmp_path):
    dst = _copy(exported, tmp_path)
    dst.write_text("version https://git-lfs.github.com/spec/v1\noid sha256:" + "0" * 64 + "\nsize 12345\n")
    with pytest.raises(ModelError, match="Git LFS pointer"):
        OnnxQPolicy.load(dst)


def test_card_hash_mismatch(exported, tmp_path):
    dst = _copy(exported, tmp_path)
    _rewrite_card(dst, sha256="0" * 64)
    with pytest.raises(ModelError, match="corrupted or replaced"):
        OnnxQPolicy.load(dst)


def test_card_io_mismatch(exported, tmp_path):
    dst = _copy(exported, tmp_path)
    card = json.loads(card_path_for(dst).read_text())
    card["inputs"][0]["name"] = "observation"
    card_path_for(dst).write_text(json.dumps(card))
    with pytest.raises(ModelError, match="do not match its card"):
        OnnxQPolicy.load(dst)


def test_observation_spec_mismatch(exported, tmp_path):
    dst = _copy(exported, tmp_path)
    with pytest.raises(ModelError, match="trained on observation spec egocentric-grid v1") as info:
        OnnxQPolicy.load(dst, expected_spec=PAPER2_V1)
    assert "paper2-xy" in str(info.value)


def test_card_that_is_not_json(exported, tmp_path):
    dst = _copy(exported, tmp_path)
    card_path_for(dst).write_text("{not json")
    with pytest.raises(ModelError, match="not valid JSON"):
        ModelCard.read(card_path_for(dst))


def test_export_of_a_training_checkpoint_records_command_and_seed(tmp_path):
    summary = train(Config(env_id="epuck/GridPaper2-v0", total_timesteps=200, num_envs=2, learning_starts=32,
                           batch_size=8, eval_every=200, hidden="8,8", seed=7, out_dir=str(tmp_path),
                           progress=False, plots=False), command="python -m ground train --seed 7")
    out = tmp_path / "m.onnx"
    card = export_checkpoint(tmp_path / summary["run_dir"].split("/")[-1] / "model.pt", out)
    assert card.training["seed"] == 7 and card.training["command"] == "python -m ground train --seed 7"
    assert card.action_names == ["up", "down", "left", "right"]
    policy = OnnxQPolicy.load(out, expected_spec=PAPER2_V1)
    assert policy.verify_reference() <= 1e-5
