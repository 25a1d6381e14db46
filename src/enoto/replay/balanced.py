"""Balanced Replay's sampler (Lee et al., CoRL 2021; docs/algorithms.md, "BR"): one priority per
transition over the offline dataset and the online buffer together, batches drawn in proportion
to the priorities, and uniform batches of each side for the density-ratio network.

Leaves 0 … M−1 are the dataset's M transitions, leaves M … M+C−1 the online ring buffer's C
slots. Offline transitions start at priority 1; every new online transition gets the running
maximum, which starts at M · f / ((1 − f) · 1000), so the first 1,000 online transitions hold
the share f of the sampling mass (the official code's rule). The learner returns new
priorities for each batch it trained on, and the maximum only grows.
"""

from __future__ import annotations

import numpy as np

from enoto.replay.buffer import BufferSettings, Replay, ReplayBuffer, new_buffer


class SumTree:
    """Non-negative priorities of ``capacity`` leaves with their sums in a binary tree, so that a
    draw in proportion to the priorities costs O(log n)."""

    def __init__(self, capacity: int):
        self.size = 1 << max(1, int(capacity - 1).bit_length())
        self.tree = np.zeros(2 * self.size, np.float64)

    def set(self, leaves: np.ndarray, values: np.ndarray) -> None:
        """Set leaf priorities (a repeated leaf keeps its last value) and refresh their parents."""
        nodes = np.asarray(leaves, np.int64) + self.size
        self.tree[nodes] = values
        nodes = np.unique(nodes // 2)
        while nodes[0] >= 1:
            self.tree[nodes] = self.tree[2 * nodes] + self.tree[2 * nodes + 1]
            if nodes[0] == 1:
                break
            nodes = np.unique(nodes // 2)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def leaves(self, count: int) -> np.ndarray:
        return self.tree[self.size : self.size + count]

    def find(self, mass: np.ndarray) -> np.ndarray:
        """The leaf where each cumulative mass in [0, total) falls. (B,) -> (B,) int."""
        mass = np.minimum(np.asarray(mass, np.float64), np.nextafter(self.total, 0.0))
        nodes = np.ones(len(mass), np.int64)
        while nodes[0] < self.size:
            left = 2 * nodes
            right = mass >= self.tree[left]
            mass = np.where(right, mass - self.tree[left], mass)
            nodes = np.where(right, left + 1, left)
        return nodes - self.size


class BalancedReplay:
    """The dataset and an online :class:`ReplayBuffer` sampled through one :class:`SumTree`."""

    def __init__(self, offline: dict[str, np.ndarray], online: ReplayBuffer, online_fraction: float):
        self.offline, self.online = offline, online
        self.num_offline = len(offline["rewards"])
        self.tree = SumTree(self.num_offline + online.capacity)
        self.tree.set(np.arange(self.num_offline), np.ones(self.num_offline))
        self.max_priority = self.num_offline * online_fraction / ((1.0 - online_fraction) * 1000.0)

    def added(self, slot: int) -> None:
        """The online transition just written to ``slot`` enters at the running maximum."""
        self.tree.set(np.asarray([self.num_offline + slot]), np.asarray([self.max_priority]))

    def sample(self, rng: np.random.Generator, batch_size: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """A stratified draw in proportion to the priorities: one leaf in each of ``batch_size``
        equal slices of the total mass. Returns the batch and its leaves."""
        segment = self.tree.total / batch_size
        leaves = self.tree.find((np.arange(batch_size) + rng.random(batch_size)) * segment)
        is_online = leaves >= self.num_offline
        batch = {}
        for key in ("observations", "actions", "rewards", "next_observations", "terminals"):
            out = np.empty((batch_size, *self.online.arrays[key].shape[1:]), np.float32)
            out[~is_online] = self.offline[key][leaves[~is_online]]
            out[is_online] = self.online.arrays[key][leaves[is_online] - self.num_offline]
            batch[key] = out
        return batch, leaves

    def update(self, leaves: np.ndarray, priorities: np.ndarray) -> None:
        self.tree.set(leaves, priorities)
        self.max_priority = max(self.max_priority, float(np.max(priorities)))

    def ratio_batches(self, rng: np.random.Generator, batch_size: int) -> dict[str, np.ndarray]:
        """Uniform offline and online samples for the density ratio (keys ``ratio_offline_*``,
        ``ratio_online_*``; the online side is empty-safe once one transition is stored)."""
        off = rng.integers(0, self.num_offline, batch_size)
        on = self.online.sample(rng, batch_size)
        return {
            "ratio_offline_observations": self.offline["observations"][off],
            "ratio_offline_actions": self.offline["actions"][off],
            "ratio_online_observations": on["observations"],
            "ratio_online_actions": on["actions"],
        }

    def state_dict(self) -> dict[str, np.ndarray]:
        return {
            "priorities": self.tree.leaves(self.num_offline + self.online.capacity).copy(),
            "max_priority": np.asarray(self.max_priority),
        }

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        count = len(state["priorities"])
        self.tree.set(np.arange(count), state["priorities"])
        self.max_priority = float(state["max_priority"])


class BalancedOnlineReplay(Replay):
    """BR's online replay behind the loop's :class:`~enoto.replay.buffer.Replay` interface: every stored
    step enters the tree at the running maximum priority, each batch is a proportional draw over
    dataset and buffer plus the density ratio's uniform batches of both sides, and the update's
    ``priorities`` (B,) come back to the batch's leaves. Saved as ``buffer`` and ``priorities``."""

    feedback_keys = ("priorities",)

    def __init__(
        self, buffer: ReplayBuffer, rng: np.random.Generator, offline: dict[str, np.ndarray], online_fraction: float
    ):
        super().__init__(buffer, rng)
        self.balanced = BalancedReplay(offline, buffer, online_fraction)

    def ready(self) -> bool:
        return len(self.buffer) > 0

    def add(self, observation, action, reward, next_observation, terminal) -> None:
        slot = self.buffer.cursor
        self.buffer.add(observation, action, reward, next_observation, terminal)
        self.balanced.added(slot)

    def sample(self, batch_size: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
        batch, leaves = self.balanced.sample(self.rng, batch_size)
        return {**batch, **self.balanced.ratio_batches(self.rng, batch_size)}, leaves

    def feedback(self, handle: np.ndarray, outputs: dict[str, np.ndarray]) -> None:
        self.balanced.update(handle, outputs["priorities"])

    def state_dict(self) -> dict[str, dict[str, np.ndarray]]:
        return {"buffer": self.buffer.state_dict(), "priorities": self.balanced.state_dict()}

    def load_state_dict(self, state: dict[str, dict[str, np.ndarray]]) -> None:
        self.buffer.load_state_dict(state["buffer"])
        if "priorities" in state:
            self.balanced.load_state_dict(state["priorities"])


def balanced_replay(
    run: BufferSettings,
    observation_dim: int,
    action_dim: int,
    arrays: dict[str, np.ndarray] | None,
    rng: np.random.Generator,
    online_fraction: float,
    saved: dict[str, dict[str, np.ndarray]] | None = None,
) -> BalancedOnlineReplay:
    """A new (or the ``saved``) buffer sampled with Balanced Replay over it and the dataset ``arrays``."""
    if arrays is None:
        raise ValueError("Balanced Replay samples the offline dataset too, which this run has not loaded")
    buffer = (
        new_buffer(run, observation_dim, action_dim, arrays, rng)
        if saved is None
        else ReplayBuffer.from_state_dict(saved["buffer"], run.buffer_capacity)
    )
    replay = BalancedOnlineReplay(buffer, rng, arrays, online_fraction)
    if saved is not None and "priorities" in saved:
        replay.balanced.load_state_dict(saved["priorities"])
    return replay
