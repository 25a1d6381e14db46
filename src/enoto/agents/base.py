"""What every learner imports (docs/architecture.md): the :class:`Learner` record a learner
module ends with, the config fields all learners share (:class:`ConfigBase`), and the pieces of
math and bookkeeping more than one learner uses. Nothing here knows any learner; the registry
that finds them and the transforms the loops call are ``enoto.agents.learner``'s.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable, Generic, Literal, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
from flax.training.train_state import TrainState

from enoto.choices import check_choices
from enoto.data.dataset import Dataset
from enoto.replay import buffer as replays

Batch = dict[str, jax.Array]
"""Keys ``observations`` (B, obs), ``actions`` (B, act), ``rewards`` (B,),
``next_observations`` (B, obs), ``terminals`` (B,) with 1.0 for true terminations; a learner
may ask for more (Cal-QL's ``returns_to_go``, SUNRISE's ``masks``)."""


StateT = TypeVar("StateT")
"""A learner's state pytree."""
ConfigT = TypeVar("ConfigT", bound="ConfigBase")
"""A learner's config dataclass."""


@dataclasses.dataclass(frozen=True, eq=False)
class Learner(Generic[StateT, ConfigT]):
    """What a loop needs from a learner; every function is pure (no jit: the transforms below
    jit them). Hashable by identity, so it can be a static argument. Generic over the learner's
    state and config types, which ``state_type`` and ``config_type`` name."""

    name: str
    """The name written into checkpoints and config.json (``learner``)."""
    config_type: type[ConfigT]
    """The learner's config dataclass (frozen; the same field names across learners)."""
    state_type: type[StateT]
    """The learner's state pytree."""
    create: Callable[[jax.Array, int, int, ConfigT], StateT]
    """(key, observation_dim, action_dim, config) -> a fresh state."""
    update: Callable[[StateT, Batch, jax.Array, ConfigT], tuple[StateT, dict]]
    """(state, batch, key, config) -> (state, info); info holds scalar metrics and ``finite``."""
    eval_action: Callable[[StateT, jax.Array], jax.Array]
    """(state, observation) -> the deterministic evaluation action."""
    explore: Callable[[StateT, jax.Array, jax.Array, jax.Array, ConfigT], jax.Array]
    """(state, observation (obs,), key, head, config) -> the data-collecting action (act,);
    ``head`` is the member Bootstrapped DQN follows in this episode."""
    diagnostics: Callable[[StateT, Batch], dict]
    """(state, batch) -> mean Q(s, a_data), ensemble std, distance of π's action to the data's."""
    switch: Callable[[StateT, ConfigT, str], StateT]
    """(state, online_config, optimizers: "restore" | "reset") -> the online learner's state."""
    dataset_arrays: Callable[[ConfigT, Dataset], dict[str, np.ndarray]] = lambda config, dataset: dataset.transitions()
    """(config, dataset) -> the dataset's transitions as the update reads them, columns beyond the
    five of ``Batch`` included (Cal-QL's ``returns_to_go``): the offline phase's data and the
    online phase's offline share."""
    make_replay: Callable[
        [
            ConfigT,
            replays.BufferSettings,
            int,
            int,
            dict[str, np.ndarray] | None,
            np.random.Generator,
            dict[str, dict[str, np.ndarray]] | None,
        ],
        replays.Replay,
    ] = replays.uniform_replay
    """(config, run, observation_dim, action_dim, arrays or None, rng, saved or None) -> the online
    phase's replay (``enoto.replay.buffer.Replay``): what it stores per step, how it writes an episode, how
    it draws batches and what it learns back from an update (``feedback_keys``). ``arrays`` are the
    dataset's (:attr:`dataset_arrays`) when the online phase mixes them in; ``saved`` is the
    buffer a resumed run saved (``Replay.state_dict``)."""
    prepare: Callable[[ConfigT, Dataset | None], ConfigT] = lambda config, dataset: config
    """(config, dataset or None) -> the config training uses, with settings that depend on the
    data resolved (IQL's reward normalisation); raises ValueError when it needs a dataset."""


@dataclasses.dataclass(frozen=True)
class ConfigBase:
    """What every learner config shares: γ, τ, the compute dtype, and the checks of common
    fields. These fields come first in every learner's config.json."""

    discount: float = 0.99
    """γ."""
    tau: float = 0.005
    """Soft target update rate of the critics: Q̄ ← τ Q + (1 − τ) Q̄ after every update."""
    compute_dtype: Literal["float32", "bfloat16"] = "float32"
    """Dtype of the matrix multiplies, accumulated in float32 (bfloat16 is faster on CPUs with
    AVX512-BF16 or AMX and on GPUs; the cpu and paper presets choose it for the SAC-N / CQL-N
    learner, docs/algorithms.md); parameters, losses and optimiser states stay float32."""

    if TYPE_CHECKING:
        # The settings every learner has, declared for the type checker only: each learner's
        # config declares them as fields with its source's defaults, in its own field order
        # (config.json's, --print-config's), which fields declared here would change.

        @property
        def num_critics(self) -> int:
            """N, the critics of the ensemble."""

        @property
        def hidden_dims(self) -> tuple[int, ...]:
            """The networks' hidden layer widths."""

        @property
        def actor_lr(self) -> float:
            """The actor's learning rate."""

        @property
        def critic_lr(self) -> float:
            """The critics' learning rate."""

        @property
        def batch_size(self) -> int:
            """Transitions per update."""

    @property
    def dtype(self):
        return jnp.bfloat16 if self.compute_dtype == "bfloat16" else jnp.float32

    def validate_common(self) -> None:
        """Raise ValueError naming the field when a shared setting cannot work, or when a field
        typed as a ``Literal`` holds none of its choices (every learner's choice lists checked
        from their one declaration)."""
        check_choices(self)
        if self.num_critics < 1:
            raise ValueError(f"num_critics must be at least 1, got {self.num_critics}")
        if not 0 < self.tau <= 1 or not 0 <= self.discount <= 1 or self.batch_size < 1:
            raise ValueError("tau must be in (0, 1], discount in [0, 1] and batch_size >= 1")


def stack(states: list[Any]) -> Any:
    """K states -> one state whose arrays have a leading axis K (the first state's static parts,
    apply functions and optimisers, which equal configs make interchangeable)."""
    treedef = jax.tree_util.tree_structure(states[0])
    per_state = [jax.tree_util.tree_leaves(s) for s in states]
    return jax.tree_util.tree_unflatten(treedef, [jnp.stack(xs) for xs in zip(*per_state)])


def unstack(states: Any, index: int) -> Any:
    return jax.tree_util.tree_map(lambda x: x[index], states)


def carry_train_state(new: Any, old: Any, optimizers: str) -> Any:
    """A switch's rule for one flax TrainState: the pre-trained parameters always; its optimiser
    state and step count with ``optimizers="restore"``, fresh ones with ``"reset"``."""
    if optimizers not in ("restore", "reset"):
        raise ValueError(f"optimizers {optimizers!r}: expected 'restore' or 'reset'")
    kept = new.replace(params=old.params)
    return kept.replace(step=old.step, opt_state=old.opt_state) if optimizers == "restore" else kept


def keep_networks(create: Callable[..., Any], state: Any, online: Any, optimizers: str) -> Any:
    """The switch every learner makes: a fresh online state built by ``create`` from ``online``,
    holding all of ``state``'s networks. Each TrainState keeps its parameters and, with
    ``optimizers="restore"``, its optimiser state and step count (:func:`carry_train_state`);
    every other array field (target parameters) is kept as it is; the update count is kept with
    "restore" and restarts with "reset"."""
    fresh = create(jax.random.PRNGKey(0), state.observation_dim, state.action_dim, online)
    kept = {}
    for field in dataclasses.fields(state):
        if not field.metadata.get("pytree_node", True):
            continue  # static dimensions: the same in both
        old, new = getattr(state, field.name), getattr(fresh, field.name)
        if isinstance(old, TrainState):
            kept[field.name] = carry_train_state(new, old, optimizers)
        elif field.name == "step":
            kept[field.name] = old if optimizers == "restore" else new
        else:
            kept[field.name] = old
    return fresh.replace(**kept)


def key_from(params: Any) -> jax.Array:
    """A PRNG key drawn from a state's parameters (the bits of their first number): a switch
    that initialises a new network gets a key that differs between seeds without one."""
    first = jnp.ravel(jax.tree_util.tree_leaves(params)[0])[0].astype(jnp.float32)
    return jax.random.PRNGKey(jax.lax.bitcast_convert_type(first, jnp.uint32))


def all_finite(*trees: Any) -> jax.Array:
    """True when every array in the pytrees is finite (the loops stop a diverged run on False)."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for t in trees for x in jax.tree_util.tree_leaves(t)]))


def soft_update(params: Any, target_params: Any, tau: float) -> Any:
    """Q̄ ← τ Q + (1 − τ) Q̄."""
    return jax.tree_util.tree_map(lambda p, t: tau * p + (1.0 - tau) * t, params, target_params)


def ensemble_diagnostics(q: jax.Array, policy_actions: jax.Array, actions: jax.Array) -> dict:
    """The paper's Fig. 1b/1c quantities on dataset transitions: mean Q(s, a_data), the std over
    members, and the mean ‖π's deterministic action − a_data‖. q: (N, B); actions: (B, act)."""
    distance = jnp.linalg.norm(policy_actions - actions, axis=-1)  # (B,)
    return {"dataset_q": jnp.mean(q), "q_std": jnp.mean(jnp.std(q, axis=0)), "action_distance": jnp.mean(distance)}


def gaussian_mean_action(state: Any, observation: jax.Array) -> jax.Array:
    """Evaluation action of a learner whose actor returns (mean, log σ) of a Gaussian around
    tanh(m(s)) (IQL, AWAC; tanh m(s) is the squashed Gaussian's too): the mean. (obs,) or (B, obs)."""
    return state.actor.apply_fn(state.actor.params, observation)[0]


def gaussian_explore(state: Any, observation: jax.Array, key: jax.Array, head: jax.Array, config: Any) -> jax.Array:
    """Exploration of the unsquashed Gaussian: a ~ N(mean, σ²) clipped to [−1, 1] (IQL's code, and
    AWAC's with ``policy_distribution="gaussian"``)."""
    del head, config
    mean, log_std = state.actor.apply_fn(state.actor.params, observation)
    return jnp.clip(mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape), -1.0, 1.0)
