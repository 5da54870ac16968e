"""Federated DQN: FedAvg arithmetic, a tiny in-process run, and Flower when installed."""

import json

import numpy as np
import pytest
import torch

import ground.training.federated
from ground.training.federated import DQNClient, FedConfig, fedavg, get_parameters, initial_parameters, run
from ground.training.dqn import evaluate
from models.errors import ConfigError
from models.networks import build_network
from twin.gridenv import make_paper2_eval


def test_fedavg_is_the_sample_weighted_average():
    a = [np.array([[1.0, 2.0]], dtype=np.float32), np.array([10.0], dtype=np.float32)]
    b = [np.array([[3.0, 6.0]], dtype=np.float32), np.array([-2.0], dtype=np.float32)]
    out = fedavg([(a, 30), (b, 10)])
    np.testing.assert_allclose(out[0], [[(30 * 1 + 10 * 3) / 40, (30 * 2 + 10 * 6) / 40]])  # [[1.5, 3.0]]
    np.testing.assert_allclose(out[1], [(30 * 10 + 10 * -2) / 40])  # [7.0]
    assert out[0].dtype == np.float32
    with pytest.raises(ConfigError):
        fedavg([])


def _tiny(tmp_path, **kw):
    return FedConfig(rounds=2, episodes_per_round=2, learning_starts=16, batch_size=8, out_dir=str(tmp_path),
                     progress=False, **kw)


def test_clients_keep_private_state_and_only_parameters_leave(tmp_path):
    config = _tiny(tmp_path)
    west, east = DQNClient(0, config), DQNClient(1, config)
    assert all(e.start_rc[1] < 5 for e in west.env.episodes) and all(e.start_rc[1] >= 5 for e in east.env.episodes)
    params = get_parameters(west.learner.q)
    out, samples, metrics = west.fit(params)
    assert [p.shape for p in out] == [p.shape for p in params]
    assert samples == len(west.buffer) > 0 and west.episodes == 2 and len(east.buffer) == 0


def test_tiny_federated_run_end_to_end(tmp_path, monkeypatch):
    averaged = []  # every FedAvg call of the run: (client results, global result)

    def spy(results):
        out = fedavg(results)
        averaged.append((results, out))
        return out

    monkeypatch.setattr(ground.training.federated, "fedavg", spy)
    summary = run(_tiny(tmp_path), command="python -m ground federated --rounds 2")
    run_dir = tmp_path / "fedavg-inprocess-s2"
    rounds = json.loads((run_dir / "rounds.json").read_text())
    assert len(rounds) == 2 and len(rounds[0]["clients"]) == 2
    assert (run_dir / "model.pt").exists() and (run_dir / "curves.png").exists()
    # each round averages both clients, weighted by the transitions each reports having collected
    assert len(averaged) == 2
    for row, (results, _) in zip(rounds, averaged):
        assert [n for _, n in results] == [c["samples"] for c in row["clients"]] and all(n > 0 for _, n in results)
    # what is saved is the last round's average, and training moved it away from the initial model
    last = np.concatenate([p.ravel() for p in averaged[-1][1]])
    np.testing.assert_array_equal(np.load(run_dir / "global_params.npy"), last)
    assert not np.allclose(last, np.concatenate([p.ravel() for p in initial_parameters(_tiny(tmp_path))]))
    saved = torch.load(run_dir / "model.pt", weights_only=False)
    np.testing.assert_array_equal(np.concatenate([v.numpy().ravel() for v in saved["state_dict"].values()]), last)
    # ... and it is the model that was tested: reloaded, it gives the reported test rollouts from every start
    net = build_network(saved["architecture"])
    net.load_state_dict(saved["state_dict"])
    again = evaluate(lambda x: net(torch.as_tensor(x, dtype=torch.float32)).detach().numpy(), make_paper2_eval(), 0)
    assert again == {k: summary["final_eval"][k] for k in again}
    again = run(_tiny(tmp_path / "again"))
    np.testing.assert_array_equal(np.load(run_dir / "global_params.npy"),
                                  np.load(tmp_path / "again" / "fedavg-inprocess-s2" / "global_params.npy"))


def test_flower_engine_matches_in_process(tmp_path):
    """Skips cleanly when the optional extra `flower` (flwr) is not installed."""
    pytest.importorskip("flwr")
    run(_tiny(tmp_path / "a"))
    run(_tiny(tmp_path / "b", engine="flower"))
    a = np.load(tmp_path / "a" / "fedavg-inprocess-s2" / "global_params.npy")
    b = np.load(tmp_path / "b" / "fedavg-flower-s2" / "global_params.npy")
    np.testing.assert_allclose(a, b, atol=1e-5)
