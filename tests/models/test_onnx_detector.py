"""The obstacle detector through the export path: parity at batch 1 and 8, one file, the runtime and its refusals."""

import json
import shutil

import numpy as np
import onnx
import pytest
import torch

from ground.training.export_coop import export_detector_checkpoint
from models.cards import ModelError, card_path_for
from models.networks_vision import TinyCNN, ViTDetector
from models.onnx_actor import OnnxActor
from models.onnx_detector import CAMERA_RGB_V1, OnnxDetector, camera_spec, preprocess


def _checkpoint(root, net, name):
    run = root / name
    run.mkdir()
    frames = np.random.default_rng(0).integers(0, 256, (8, 39, 52, 3), dtype=np.uint8)
    np.save(run / "reference_frames.npy", frames)
    torch.save({"architecture": net.architecture(), "state_dict": net.state_dict(), "command": "python -m ground train-vit (test)",
                "seed": 3, "model": name, "input_spec": CAMERA_RGB_V1.to_dict(), "metrics": {"test": {"sector_macro_f1": 0.5}}},
               run / "model.pt")
    return run / "model.pt", frames


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("det")
    torch.manual_seed(0)
    vit = ViTDetector(dim=32, depth=2, heads=4, mlp_dim=64).eval()
    checkpoint, frames = _checkpoint(root, vit, "vit")
    out = root / "vit.onnx"
    card = export_detector_checkpoint(checkpoint, out)
    return vit, out, card, frames


def test_vit_export_is_one_checked_file_equal_to_torch_at_any_batch(exported):
    vit, out, card, frames = exported
    onnx.checker.check_model(onnx.load(str(out)), full_check=True)
    assert not list(out.parent.glob("*.data")) and card.inputs[0].shape == ("batch", CAMERA_RGB_V1.size)
    assert [t.name for t in card.outputs] == ["sector_logits", "distance_logits"]
    assert card.reference["max_abs_diff_at_export"] <= 1e-5 and card.observation_spec["hash"] == CAMERA_RGB_V1.hash
    assert card.training["seed"] == 3 and card.training["architecture"]["class"] == "ViTDetector"
    detector = OnnxDetector.load(out)
    assert detector.verify_reference() <= 1e-5
    for batch in (1, 3, 8):  # the batch stays symbolic (exported with a batch of 4)
        x = preprocess(frames[:batch])
        with torch.no_grad():
            s, d = vit(torch.as_tensor(x))
        got_s, got_d = detector.session.run(None, {"rgb": x})
        np.testing.assert_allclose(got_s, s.numpy(), atol=1e-5)
        np.testing.assert_allclose(got_d, d.numpy(), atol=1e-5)
    detection = detector.detect(frames[0])
    assert len(detection.sector_prob) == 3 and 0 <= detection.distance_bin < 5
    assert detection.sectors == tuple(p >= 0.5 for p in detection.sector_prob)
    assert sum(detection.distance_prob) == pytest.approx(1.0, abs=1e-5)
    assert detection.nearest_range_m[0] < detection.nearest_range_m[1]


def test_cnn_exports_the_same_way(tmp_path):
    torch.manual_seed(1)
    checkpoint, frames = _checkpoint(tmp_path, TinyCNN().eval(), "cnn")
    card = export_detector_checkpoint(checkpoint, tmp_path / "cnn.onnx")
    assert card.reference["max_abs_diff_at_export"] <= 1e-5
    assert OnnxDetector.load(tmp_path / "cnn.onnx").verify_reference() <= 1e-5


def test_preprocess_is_rgb_over_255_flattened_and_checks_the_shape():
    frame = np.arange(39 * 52 * 3, dtype=np.int64).reshape(39, 52, 3) % 256
    x = preprocess(frame.astype(np.uint8))
    assert x.shape == (1, CAMERA_RGB_V1.size) and x.dtype == np.float32
    assert x[0, 3 * 52 + 2] == pytest.approx(frame[1, 0, 2] / 255)  # row 1, column 0, blue
    with pytest.raises(ModelError, match=r"\[39, 52, 3\]"):
        preprocess(np.zeros((64, 64, 3), np.uint8))


def test_runtime_refuses_other_specs_and_other_models(exported, tmp_path):
    _, out, _, _ = exported
    with pytest.raises(ModelError, match="observation spec"):
        OnnxDetector.load(out, expected_spec=camera_spec(64, 48))
    with pytest.raises(ModelError, match="observation spec"):
        OnnxActor.load(out)  # a detector is not an actor
    dst = tmp_path / "vit.onnx"
    shutil.copy(out, dst)
    shutil.copy(card_path_for(out), card_path_for(dst))
    dst.write_bytes(b"version https://git-lfs.github.com/spec/v1\noid sha256:abc\nsize 12\n")
    with pytest.raises(ModelError, match="LFS"):
        OnnxDetector.load(dst)
    shutil.copy(out, dst)
    card = json.loads(card_path_for(dst).read_text())
    card["outputs"][1]["shape"] = ["batch", 7]
    card_path_for(dst).write_text(json.dumps(card))
    with pytest.raises(ModelError, match="batch"):
        OnnxDetector.load(dst)


def test_export_refuses_a_checkpoint_of_another_input_spec(tmp_path):
    net = TinyCNN()
    run = tmp_path / "r"
    run.mkdir()
    torch.save({"architecture": net.architecture(), "state_dict": net.state_dict(), "input_spec": camera_spec(64, 48).to_dict()},
               run / "model.pt")
    with pytest.raises(ModelError, match="input spec"):
        export_detector_checkpoint(run / "model.pt", tmp_path / "x.onnx")
