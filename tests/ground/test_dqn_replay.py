"""Sum tree, prioritized replay (paper 000 eq. 9-12) and the double-Q target (eq. 14)."""

import numpy as np
import pytest
import torch

from ground.training.replay_buffer import PrioritizedReplayBuffer, ReplayBuffer, ReplayBufferError, SumTree
from ground.training.dqn import Learner, td_target


def test_sum_tree_updates_keep_every_node_the_sum_of_its_children():
    tree = SumTree(10)
    tree.update(np.arange(10), np.arange(10, dtype=float))
    assert tree.total == pytest.approx(45.0)
    tree.update(np.array([3, 7, 7]), np.array([100.0, 0.5, 2.0]))  # repeated index: the last write wins
    assert tree.get(np.array([3, 7])).tolist() == [100.0, 2.0]
    internal = np.arange(1, tree.leaves)
    np.testing.assert_allclose(tree.tree[internal], tree.tree[2 * internal] + tree.tree[2 * internal + 1])
    assert tree.total == pytest.approx(45.0 - 3 - 7 + 100 + 2)
    with pytest.raises(ReplayBufferError):
        tree.update(np.array([10]), np.array([1.0]))


def test_sum_tree_samples_proportionally_chi_square():
    rng = np.random.default_rng(0)
    priorities = np.array([1.0, 2.0, 3.0, 4.0, 0.0, 10.0, 0.5])
    tree = SumTree(len(priorities))
    tree.update(np.arange(len(priorities)), priorities)
    draws = tree.find(rng.random(200_000) * tree.total)
    counts = np.bincount(draws, minlength=len(priorities))
    assert counts[4] == 0  # zero priority is never drawn
    expected = priorities / priorities.sum() * len(draws)
    keep = expected > 0
    chi2 = float((((counts - expected) ** 2)[keep] / expected[keep]).sum())
    assert chi2 < 22.46  # 5 degrees of freedom, p = 0.001


def test_prioritized_buffer_priorities_and_importance_weights_match_the_formula():
    rng = np.random.default_rng(1)
    buf = PrioritizedReplayBuffer(16, 3, rng, alpha=0.6, eps=1e-3)
    obs = rng.normal(size=(5, 3)).astype(np.float32)
    slots = buf.add(obs, np.arange(5), np.zeros(5), obs, np.zeros(5))
    td = np.array([0.5, -2.0, 0.0, 1.0, 3.0])
    buf.update_priorities(slots, td)
    q = (np.abs(td) + 1e-3) ** 0.6  # eq. 9, numerator of eq. 10
    p = q / q.sum()  # eq. 10
    np.testing.assert_allclose(buf.probabilities(slots), p)
    beta = 0.7
    w = (5 * p) ** -beta  # eq. 11, M = 5 stored transitions
    np.testing.assert_allclose(buf.importance_weights(slots, beta), w / w.max(), rtol=1e-6)  # eq. 12, batch max
    some = slots[[0, 3]]  # a batch without the rarest transition: normalised by its own max
    np.testing.assert_allclose(buf.importance_weights(some, beta), w[[0, 3]] / w[[0, 3]].max(), rtol=1e-6)
    buf.normalize = "memory"  # Schaul / baselines: by the largest weight in the memory
    np.testing.assert_allclose(buf.importance_weights(some, beta), w[[0, 3]] / w.max(), rtol=1e-6)
    buf.normalize = "batch"
    batch = buf.sample(4000, beta)
    freq = np.bincount(batch["indices"], minlength=5) / 4000
    np.testing.assert_allclose(freq, p, atol=0.02)
    assert batch["weights"].max() <= 1.0 + 1e-6
    assert buf.max_priority == pytest.approx(3.001)  # new transitions enter at the largest q


def test_uniform_buffer_has_unit_weights():
    buf = ReplayBuffer(8, 2, np.random.default_rng(0))
    buf.add(np.ones((3, 2)), np.zeros(3), np.zeros(3), np.ones((3, 2)), np.zeros(3))
    batch = buf.sample(5)
    assert batch["weights"].tolist() == [1.0] * 5 and set(batch["indices"]) <= {0, 1, 2}


def test_double_target_differs_from_max_target_on_a_crafted_case():
    q_target_next = torch.tensor([[1.0, 5.0, 2.0]])
    q_online_next = torch.tensor([[3.0, 0.0, 1.0]])  # the online net prefers action 0
    r, done = torch.tensor([0.5]), torch.tensor([0.0])
    double = td_target(q_target_next, q_online_next, r, done, 0.9, double=True)
    plain = td_target(q_target_next, q_target_next, r, done, 0.9, double=False)
    assert double.item() == pytest.approx(0.5 + 0.9 * 1.0)  # target net's value of the online argmax
    assert plain.item() == pytest.approx(0.5 + 0.9 * 5.0)  # max of the target net
    assert td_target(q_target_next, q_online_next, r, torch.tensor([1.0]), 0.9, True).item() == pytest.approx(0.5)


def test_learner_loss_is_the_importance_weighted_mean_square():
    torch.manual_seed(0)
    learner = Learner(3, 2, (8,), 1e-3, 0.9, double=True, max_grad_norm=0)
    rng = np.random.default_rng(0)
    batch = {"obs": rng.normal(size=(6, 3)).astype(np.float32), "next_obs": rng.normal(size=(6, 3)).astype(np.float32),
             "actions": rng.integers(0, 2, 6), "rewards": rng.normal(size=6).astype(np.float32),
             "dones": np.zeros(6, dtype=np.float32), "weights": rng.uniform(0.1, 1, 6).astype(np.float32)}
    with torch.no_grad():
        q = learner.q(torch.as_tensor(batch["obs"])).numpy()[np.arange(6), batch["actions"]]
        nxt_t = learner.target(torch.as_tensor(batch["next_obs"])).numpy()
        nxt_o = learner.q(torch.as_tensor(batch["next_obs"])).numpy()
    target = batch["rewards"] + 0.9 * nxt_t[np.arange(6), nxt_o.argmax(1)]
    expected = float(np.mean(batch["weights"] * (q - target) ** 2))  # eq. 15
    loss, td = learner.update(batch)
    assert loss == pytest.approx(expected, rel=1e-5)
    np.testing.assert_allclose(td, q - target, rtol=1e-5, atol=1e-6)
