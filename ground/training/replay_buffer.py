"""Replay memories for the DQN family: uniform, and proportional prioritized (PER).

Prioritized replay follows the PDQN paper (seed 000_*, sect. 4.2) and Schaul et al.
2016, which it restates:

* eq. 9   priority        q_j = |delta_j| + eps
* eq. 10  probability     P(j) = q_j^alpha / sum_k q_k^alpha
* eq. 11  IS weight       v_j = (1/M * 1/P(j))^beta = (M P(j))^-beta
* eq. 12  normalised      v_j / max_k v_k

Interpretations (the paper's eq. 12 is garbled in our copy): the paper's text calls eq.
11 the weight "within the retention pool" and eq. 12 the weight "within the minibatch",
so we divide by the largest weight *of the minibatch* (``normalize="batch"``, the
default). Schaul's Algorithm 1 as OpenAI baselines implements it divides by the largest
weight of the whole memory, (M min_k P(k))^-beta (``normalize="memory"``); measured here
that shrinks every update (one near-zero priority in 1e5 makes all weights tiny) and
PDQN then needed ~1.5x the steps of plain DQN to reach the bench's threshold. Either way
weights only scale updates down. M is the number of stored transitions. New
transitions enter at the largest priority seen so far, so each is replayed at least
once with high probability. The sum tree is a flat array; a batch is sampled and updated
with numpy level by level (no Python loop over samples): sampling is stratified (one
uniform draw in each of B equal segments of the total), as in Schaul's paper.
"""

from __future__ import annotations

import numpy as np

from ground.errors import GroundError


class ReplayBufferError(GroundError):
    """A replay memory was asked for something it cannot give."""


class SumTree:
    """A complete binary tree over ``capacity`` leaves (rounded up to a power of two).

    ``tree[1]`` is the total; node ``i`` has children ``2i`` and ``2i + 1``; leaf ``k`` is
    node ``size + k``. All operations take index arrays.
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ReplayBufferError(f"sum tree capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.leaves = 1 << int(np.ceil(np.log2(max(capacity, 2))))
        self.depth = int(np.log2(self.leaves))
        self.tree = np.zeros(2 * self.leaves, dtype=np.float64)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def get(self, index: np.ndarray) -> np.ndarray:
        return self.tree[self.leaves + np.asarray(index, dtype=np.int64)]

    def update(self, index: np.ndarray, value: np.ndarray) -> None:
        """Set leaves ``index`` to ``value`` and refresh their ancestors (batched)."""
        index = np.asarray(index, dtype=np.int64)
        value = np.asarray(value, dtype=np.float64)
        if index.size == 0:
            return
        if (index < 0).any() or (index >= self.capacity).any():
            raise ReplayBufferError(f"sum tree index out of range [0, {self.capacity})")
        if not np.isfinite(value).all() or (value < 0).any():
            raise ReplayBufferError("sum tree values must be finite and >= 0")
        node = self.leaves + index
        self.tree[node] = value  # for repeated indices the last write wins, as in a loop
        node = np.unique(node // 2)
        while node[0] >= 1:
            self.tree[node] = self.tree[2 * node] + self.tree[2 * node + 1]
            if node[0] == 1:
                break
            node = np.unique(node // 2)

    def find(self, mass: np.ndarray) -> np.ndarray:
        """Leaf indices whose prefix-sum interval contains each ``mass`` (batched descent)."""
        mass = np.array(mass, dtype=np.float64)
        node = np.ones(mass.shape, dtype=np.int64)
        for _ in range(self.depth):
            left = self.tree[2 * node]
            right = mass > left
            mass = np.where(right, mass - left, mass)
            node = 2 * node + right
        return np.minimum(node - self.leaves, self.capacity - 1)


class ReplayBuffer:
    """A ring buffer of transitions (obs, action, reward, next_obs, done), sampled uniformly."""

    prioritized = False

    def __init__(self, capacity: int, obs_dim: int, rng: np.random.Generator) -> None:
        if capacity < 1:
            raise ReplayBufferError(f"buffer size must be >= 1, got {capacity}")
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.dones = np.zeros(capacity, dtype=np.float32)
        self.size = 0
        self.pos = 0
        self.rng = rng

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
            dones: np.ndarray) -> np.ndarray:
        """Store a batch of transitions; returns the slots they went to."""
        k = len(actions)
        slots = (self.pos + np.arange(k)) % self.capacity
        self.obs[slots] = obs
        self.next_obs[slots] = next_obs
        self.actions[slots] = actions
        self.rewards[slots] = rewards
        self.dones[slots] = dones
        self.pos = int((self.pos + k) % self.capacity)
        self.size = min(self.size + k, self.capacity)
        return slots

    def _batch(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {"obs": self.obs[idx], "actions": self.actions[idx], "rewards": self.rewards[idx],
                "next_obs": self.next_obs[idx], "dones": self.dones[idx], "indices": idx}

    def sample(self, batch_size: int, beta: float = 1.0) -> dict[str, np.ndarray]:
        if self.size == 0:
            raise ReplayBufferError("cannot sample from an empty replay buffer")
        idx = self.rng.integers(0, self.size, batch_size)
        batch = self._batch(idx)
        batch["weights"] = np.ones(batch_size, dtype=np.float32)
        return batch

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        """Uniform replay keeps no priorities."""

    def state_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("obs", "next_obs", "actions", "rewards", "dones", "size", "pos")}


class PrioritizedReplayBuffer(ReplayBuffer):
    """Proportional prioritized replay (eq. 9-12) on a ``SumTree``."""

    prioritized = True

    def __init__(self, capacity: int, obs_dim: int, rng: np.random.Generator, alpha: float = 0.6,
                 eps: float = 1e-3, normalize: str = "batch") -> None:
        super().__init__(capacity, obs_dim, rng)
        if normalize not in ("batch", "memory"):
            raise ReplayBufferError(f"PER weight normalisation must be 'batch' or 'memory', got {normalize!r}")
        self.normalize = normalize
        if not 0.0 <= alpha <= 1.0:
            raise ReplayBufferError(f"PER alpha must be in [0, 1], got {alpha}")
        if eps <= 0:
            raise ReplayBufferError(f"PER eps must be > 0, got {eps}")
        self.alpha = alpha
        self.eps = eps
        self.tree = SumTree(capacity)
        self.max_priority = 1.0  # q_j (before ^alpha) given to new transitions

    def add(self, obs, actions, rewards, next_obs, dones) -> np.ndarray:  # type: ignore[override]
        slots = super().add(obs, actions, rewards, next_obs, dones)
        self.tree.update(slots, np.full(len(slots), self.max_priority ** self.alpha))
        return slots

    def probabilities(self, indices: np.ndarray) -> np.ndarray:
        """P(j) of eq. 10 for stored slots."""
        return self.tree.get(indices) / self.tree.total

    def importance_weights(self, indices: np.ndarray, beta: float) -> np.ndarray:
        """(M P(j))^-beta (eq. 11) divided by the largest weight (eq. 12) of the batch or the memory."""
        m = self.size
        w = (m * self.probabilities(indices)) ** -beta
        if self.normalize == "batch":
            return (w / w.max()).astype(np.float32)
        p_min = float(self.tree.tree[self.tree.leaves:self.tree.leaves + m].min()) / self.tree.total
        return (w / (m * p_min) ** -beta).astype(np.float32)

    def sample(self, batch_size: int, beta: float = 0.4) -> dict[str, np.ndarray]:
        if self.size == 0:
            raise ReplayBufferError("cannot sample from an empty replay buffer")
        total = self.tree.total
        segment = total / batch_size
        mass = (np.arange(batch_size) + self.rng.random(batch_size)) * segment
        idx = self.tree.find(np.minimum(mass, np.nextafter(total, 0)))
        idx = np.minimum(idx, self.size - 1)
        batch = self._batch(idx)
        batch["weights"] = self.importance_weights(idx, beta)
        return batch

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        """q_j = |delta_j| + eps (eq. 9); the tree stores q_j^alpha (eq. 10's numerator)."""
        q = np.abs(np.asarray(td_errors, dtype=np.float64)) + self.eps
        self.max_priority = max(self.max_priority, float(q.max()))
        self.tree.update(indices, q ** self.alpha)


def make_buffer(prioritized: bool, capacity: int, obs_dim: int, rng: np.random.Generator, alpha: float = 0.6,
                eps: float = 1e-3, normalize: str = "batch") -> ReplayBuffer:
    if prioritized:
        return PrioritizedReplayBuffer(capacity, obs_dim, rng, alpha, eps, normalize)
    return ReplayBuffer(capacity, obs_dim, rng)
