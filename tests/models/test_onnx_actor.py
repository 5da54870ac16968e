"""The MADDPG actor through the export path: parity, card, torch-free runtime, refusals."""

import json
import shutil

import numpy as np
import onnx
import pytest
import torch

from ground.training.export_coop import export_actor_checkpoint
from ground.training.maddpg import Config, train
from models.cards import ModelError, card_path_for, sha256_file
from models.constants import EPUCK
from models.coop_observation import COOP_V1, coop_spec
from models.networks_marl import build_marl_network
from models.onnx_actor import OnnxActor


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("actor")
    train(Config(total_timesteps=200, learning_starts=100, batch_size=32, eval_every=0, eval_episodes=1, hidden="16,16",
                 env_kwargs='{"n_robots": 2, "max_steps": 30}', out_dir=str(root), run_name="run", progress=False),
          command="python -m ground train-maddpg (test)")
    checkpoint = root / "run" / "final.pt"
    out = root / "actor.onnx"
    card = export_actor_checkpoint(checkpoint, out)
    return checkpoint, out, card


def test_export_is_checked_equal_to_torch_and_carded(exported):
    checkpoint, out, card = exported
    onnx.checker.check_model(onnx.load(str(out)), full_check=True)
    assert not list(out.parent.glob("*.onnx.data"))
    assert card.sha256 == sha256_file(out) and card.inputs[0].shape == ("batch", COOP_V1.size)
    assert card.observation_spec["hash"] == COOP_V1.hash and card.action_names == ["left_wheel", "right_wheel"]
    assert card.training["command"].startswith("python -m ground train-maddpg") and card.training["seed"] == 1
    assert [len(b["inputs"]["obs"]) for b in card.reference["inputs"]] == [1, 8]
    data = torch.load(checkpoint, weights_only=False)
    ensemble = build_marl_network(data["architecture"])
    ensemble.load_state_dict(data["state_dict"])
    actor = OnnxActor.load(out)
    assert actor.verify_reference() <= 1e-5
    obs = np.random.default_rng(3).uniform(-1, 1, (8, COOP_V1.size)).astype(np.float32)
    with torch.no_grad():
        expected = ensemble(torch.as_tensor(obs)[None])[0].numpy()
    for batch in (1, 8):
        np.testing.assert_allclose(actor.action(obs[:batch]), expected[:batch], atol=1e-5)
    left, right = actor.wheel_speeds_radps(obs[0])
    assert left == pytest.approx(expected[0, 0] * EPUCK.max_wheel_speed_radps, abs=1e-4)
    assert abs(left) <= EPUCK.max_wheel_speed_radps and abs(right) <= EPUCK.max_wheel_speed_radps


def _copy(out, tmp_path):
    dst = tmp_path / out.name
    shutil.copy(out, dst)
    shutil.copy(card_path_for(out), card_path_for(dst))
    return dst


def test_runtime_refuses_another_spec_and_bad_files(exported, tmp_path):
    _, out, _ = exported
    with pytest.raises(ModelError, match="observation spec"):
        OnnxActor.load(out, expected_spec=coop_spec(4))
    dst = _copy(out, tmp_path)
    dst.write_bytes(dst.read_bytes()[:-100])
    with pytest.raises(ModelError, match="truncated"):
        OnnxActor.load(dst)
    dst = _copy(out, tmp_path)
    card = json.loads(card_path_for(dst).read_text())
    card["action_names"] = ["q0", "q1"]
    card_path_for(dst).write_text(json.dumps(card))
    with pytest.raises(ModelError, match="wheel commands"):
        OnnxActor.load(dst)
    with pytest.raises(ModelError, match="observation has"):
        OnnxActor.load(out).action(np.zeros(5, np.float32))


def test_export_refuses_a_checkpoint_of_another_spec(exported, tmp_path):
    checkpoint, _, _ = exported
    data = torch.load(checkpoint, weights_only=False)
    data["obs_spec"] = coop_spec(2).to_dict()
    bad = tmp_path / "bad.pt"
    torch.save(data, bad)
    with pytest.raises(ModelError, match="observation spec"):
        export_actor_checkpoint(bad, tmp_path / "bad.onnx")
    with pytest.raises(ModelError, match="missing"):
        export_actor_checkpoint(tmp_path / "none.pt", tmp_path / "x.onnx")
