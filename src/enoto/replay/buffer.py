"""Replay: a fixed-capacity ring buffer of transitions built from one column schema (and loaded
from the columns a saved buffer holds), sampling that mixes the offline dataset with online
experience at a ratio, and :class:`Replay`, the one interface between the online loop and a
learner's way of storing and drawing its data (docs/architecture.md)."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from enoto.data.dataset import returns_to_go
from enoto.ensemble.exploration import bootstrap_masks


class BufferSettings(Protocol):
    """The run's settings an online replay reads (``enoto.run.config.RunConfig`` has them)."""

    @property
    def buffer_capacity(self) -> int:
        """Transitions the buffer holds before it overwrites the oldest."""

    @property
    def online_buffer(self) -> str:
        """ "empty", or "offline": the buffer starts holding the dataset."""

    @property
    def offline_ratio(self) -> float:
        """The share of each batch drawn from the dataset."""


class ReplayBuffer:
    """Ring buffer of (s, a, r, s', d). Oldest transitions are overwritten once full."""

    def __init__(
        self, capacity: int, observation_dim: int, action_dim: int, num_masks: int = 0, extra_keys: tuple[str, ...] = ()
    ):
        """``num_masks`` > 0 stores a bootstrap mask (N,) with every transition (key ``masks``);
        ``extra_keys`` are scalar columns a learner reads (Cal-QL's ``returns_to_go``)."""
        self._allocate(capacity, buffer_columns(observation_dim, action_dim, num_masks, extra_keys))

    @classmethod
    def from_columns(cls, capacity: int, columns: dict[str, tuple[int, ...]]) -> "ReplayBuffer":
        """A buffer of the schema ``columns`` (column -> shape of one entry; :func:`buffer_columns`)."""
        buffer = cls.__new__(cls)
        buffer._allocate(capacity, columns)
        return buffer

    @classmethod
    def from_state_dict(cls, state: dict[str, np.ndarray], capacity: int) -> "ReplayBuffer":
        """A saved buffer (:meth:`state_dict`) with the columns it was saved with."""
        columns = {k: tuple(v.shape[1:]) for k, v in state.items() if k not in ("cursor", "size")}
        buffer = cls.from_columns(capacity, columns)
        buffer.load_state_dict(state)
        return buffer

    def _allocate(self, capacity: int, columns: dict[str, tuple[int, ...]]) -> None:
        self.capacity = int(capacity)
        self.arrays = {
            k: (np.ones if k == "masks" else np.zeros)((capacity, *shape), np.float32) for k, shape in columns.items()
        }
        self.size = 0
        self.cursor = 0

    @property
    def columns(self) -> dict[str, tuple[int, ...]]:
        return {k: v.shape[1:] for k, v in self.arrays.items()}

    def __len__(self) -> int:
        return self.size

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.arrays)

    def add(self, observation, action, reward, next_observation, terminal, mask=None) -> None:
        i = self.cursor
        a = self.arrays
        if mask is not None:
            a["masks"][i] = mask
        a["observations"][i] = observation
        a["actions"][i] = action
        a["rewards"][i] = reward
        a["next_observations"][i] = next_observation
        a["terminals"][i] = float(terminal)
        self.cursor = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def extend(self, transitions: dict[str, np.ndarray]) -> None:
        """Append many transitions at once (e.g. seeding with the offline dataset)."""
        n = len(transitions["rewards"])
        if n > self.capacity:
            transitions = {k: v[-self.capacity :] for k, v in transitions.items()}
            n = self.capacity
        idx = (self.cursor + np.arange(n)) % self.capacity
        for k in self.keys:
            self.arrays[k][idx] = transitions[k]
        self.cursor = int((self.cursor + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int) -> dict[str, np.ndarray]:
        idx = rng.integers(0, self.size, size=batch_size)
        return {k: v[idx] for k, v in self.arrays.items()}

    def state_dict(self) -> dict[str, np.ndarray]:
        return {
            **{k: v[: self.size] if self.size < self.capacity else v for k, v in self.arrays.items()},
            "cursor": np.asarray(self.cursor),
            "size": np.asarray(self.size),
        }

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        missing = sorted(set(self.keys) - set(state))
        if missing:
            raise ValueError(f"the saved buffer has no column(s) {', '.join(missing)}")
        size = int(state["size"])
        for k in self.keys:
            self.arrays[k][:size] = state[k][:size]
        self.size, self.cursor = size, int(state["cursor"])


def sample_mixed(
    rng: np.random.Generator,
    online: ReplayBuffer,
    offline: dict[str, np.ndarray] | None,
    batch_size: int,
    offline_ratio: float,
) -> dict[str, np.ndarray]:
    """A batch with round(offline_ratio · batch_size) offline transitions, the rest online."""
    if offline is None or offline_ratio <= 0:
        return online.sample(rng, batch_size)
    n_off = int(round(offline_ratio * batch_size)) if len(online) else batch_size  # no online episode stored yet
    idx = rng.integers(0, len(offline["rewards"]), size=n_off)
    off = {k: offline[k][idx] for k in online.keys if k in offline}
    if "masks" in online.arrays:  # offline samples get fresh bootstrap masks
        off["masks"] = bootstrap_masks(rng, n_off, online.arrays["masks"].shape[1])
    if n_off >= batch_size:
        return off
    on = online.sample(rng, batch_size - n_off)
    return {k: np.concatenate([off[k], on[k]]) for k in online.keys}


# ---------------------------------------------------------------------------------------------
# The online phase's replay: the one interface the loop speaks to (a learner's ``make_replay``).


class Replay:
    """One seed's online replay, as the online loop uses it: ``add`` every environment step,
    ``end_episode`` when an episode ends, ``sample`` a batch per update (with a handle that
    ``feedback`` gets back together with the update's ``feedback_keys`` outputs), and
    ``state_dict`` / ``load_state_dict`` for checkpoints (file name -> arrays).

    This base stores every step in a :class:`ReplayBuffer` and draws batches uniformly,
    ``offline_ratio`` of each from the dataset's ``offline`` arrays (:func:`sample_mixed`). It
    also holds the two ways its columns can grow: SUNRISE's bootstrap masks (``num_masks`` > 0:
    a Bernoulli(0.5) mask per member drawn with each step, fresh ones for offline samples) and
    whole-episode writing (``episode_discount`` set: an episode is kept until it ends and stored
    with its Monte-Carlo returns-to-go, Cal-QL's ``returns_to_go`` column).
    """

    feedback_keys: tuple[str, ...] = ()
    """Update outputs (per seed) that :meth:`feedback` reads; the loop takes them out of the metrics."""

    def __init__(
        self,
        buffer: ReplayBuffer,
        rng: np.random.Generator,
        offline: dict[str, np.ndarray] | None = None,
        offline_ratio: float = 0.0,
        episode_discount: float | None = None,
    ):
        self.buffer, self.rng = buffer, rng
        self.offline = offline if offline is not None and offline_ratio > 0 else None
        self.offline_ratio = offline_ratio
        self.num_masks = buffer.arrays["masks"].shape[1] if "masks" in buffer.arrays else 0
        self.episode_discount = episode_discount
        self.pending: list[tuple] = []

    def __len__(self) -> int:
        return len(self.buffer)

    def ready(self) -> bool:
        """Whether a batch can be drawn (an offline share or at least one stored step)."""
        return self.offline is not None or len(self.buffer) > 0

    def add(self, observation, action, reward, next_observation, terminal) -> None:
        mask = bootstrap_masks(self.rng, 1, self.num_masks)[0] if self.num_masks else None
        if self.episode_discount is not None:
            self.pending.append((observation, action, reward, next_observation, float(terminal), mask))
        else:
            self.buffer.add(observation, action, reward, next_observation, terminal, mask)

    def end_episode(self) -> None:
        if self.pending:
            assert self.episode_discount is not None  # steps wait in pending only with it
            self.buffer.extend(episode_with_returns(self.pending, self.episode_discount))
            self.pending = []

    def sample(self, batch_size: int) -> tuple[dict[str, np.ndarray], Any]:
        return sample_mixed(self.rng, self.buffer, self.offline, batch_size, self.offline_ratio), None

    def feedback(self, handle: Any, outputs: dict[str, np.ndarray]) -> None:
        """What an update on the batch of ``handle`` returned under ``feedback_keys`` (none here)."""

    def state_dict(self) -> dict[str, dict[str, np.ndarray]]:
        """file name in the run folder's checkpoints (``RunFolder.replay_files``) -> arrays."""
        return {"buffer": self.buffer.state_dict()}

    def load_state_dict(self, state: dict[str, dict[str, np.ndarray]]) -> None:
        self.buffer.load_state_dict(state["buffer"])


def buffer_columns(
    observation_dim: int, action_dim: int, num_masks: int = 0, extra_keys: tuple[str, ...] = ()
) -> dict[str, tuple[int, ...]]:
    """The one schema of a replay buffer: column -> shape of one transition's entry."""
    columns = {
        "observations": (observation_dim,),
        "actions": (action_dim,),
        "rewards": (),
        "next_observations": (observation_dim,),
        "terminals": (),
    }
    if num_masks:
        columns["masks"] = (num_masks,)
    columns.update({key: () for key in extra_keys})
    return columns


def uniform_replay(
    config: Any,
    run: BufferSettings,
    observation_dim: int,
    action_dim: int,
    arrays: dict[str, np.ndarray] | None,
    rng: np.random.Generator,
    saved: dict[str, dict[str, np.ndarray]] | None = None,
    num_masks: int = 0,
    episode_discount: float | None = None,
) -> Replay:
    """The replay most learners use (a learner's ``make_replay``): :func:`new_buffer`, or the
    ``saved`` one of a resumed run, sampled uniformly with ``run.offline_ratio`` of each batch from
    ``arrays``; ``num_masks`` and ``episode_discount`` as in :class:`Replay`."""
    del config
    extra = ("returns_to_go",) if episode_discount is not None else ()
    buffer = (
        ReplayBuffer.from_state_dict(saved["buffer"], run.buffer_capacity)
        if saved is not None
        else new_buffer(run, observation_dim, action_dim, arrays, rng, num_masks, extra)
    )
    return Replay(buffer, rng, arrays, run.offline_ratio, episode_discount)


def new_buffer(
    run: BufferSettings,
    observation_dim: int,
    action_dim: int,
    arrays: dict[str, np.ndarray] | None,
    rng: np.random.Generator,
    num_masks: int = 0,
    extra_keys: tuple[str, ...] = (),
) -> ReplayBuffer:
    """An empty buffer of ``run.buffer_capacity`` with the columns :func:`buffer_columns` names,
    holding the whole dataset ``arrays`` first when ``run.online_buffer`` is "offline" (with
    fresh bootstrap masks when ``num_masks``)."""
    buffer = ReplayBuffer.from_columns(
        run.buffer_capacity, buffer_columns(observation_dim, action_dim, num_masks, extra_keys)
    )
    if run.online_buffer == "offline" and arrays is not None:
        seeded = dict(arrays)
        if num_masks:
            seeded["masks"] = bootstrap_masks(rng, len(arrays["rewards"]), num_masks)
        buffer.extend(seeded)
    return buffer


def episode_with_returns(steps: list[tuple], discount: float) -> dict[str, np.ndarray]:
    """An ended episode's (s, a, r, s', d, mask) steps as buffer columns, with its returns-to-go
    (no bootstrap at a timeout, as for the dataset)."""
    obs, actions, step_rewards, next_obs, step_terminals, masks = zip(*steps)
    rewards, terminals = np.asarray(step_rewards, np.float32), np.asarray(step_terminals, np.float32)
    out = {
        "observations": np.asarray(obs, np.float32),
        "actions": np.asarray(actions, np.float32),
        "rewards": rewards,
        "next_observations": np.asarray(next_obs, np.float32),
        "terminals": terminals,
        "returns_to_go": returns_to_go(rewards, terminals, np.zeros(len(rewards), np.int64), discount),
    }
    if masks[0] is not None:
        out["masks"] = np.asarray(masks, np.float32)
    return out
