"""The one interface between a learner and everything around it (docs/algorithms.md, "Learners").

A learner is a module under ``enoto.agents`` that reads top to bottom (its config dataclass, its
state pytree, its losses as module-level pure functions, its update and its acting rules) and
ends with one :class:`Learner` record of those pure functions. The training loops, the switch,
checkpoints, sweeps, the API and the CLI speak only to that record, through the transforms
below, which build every jitted variant once for all learners:

- ``update_seeds``: one update for K seeds at once (vmapped over a leading seed axis);
- ``update_many_seeds``: ``num_steps`` updates fused in one ``lax.scan`` per seed, each on a
  batch drawn uniformly from device-resident data, vmapped over seeds;
- ``explore_actions`` / ``eval_action``: acting for K seeds, and the deterministic policy;
- ``update_and_explore_seeds``: the online loop's step, one update and the next step's
  exploring actions from the updated state in one call;
- ``diagnostics_seeds``: the paper's Fig. 1 quantities on a fixed dataset batch.

A learner's state and config types identify it: :func:`learner_for` takes either.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from typing import Any, Callable, Literal

import jax
import jax.numpy as jnp
from flax.training.train_state import TrainState

Batch = dict[str, jax.Array]
"""Keys ``observations`` (B, obs), ``actions`` (B, act), ``rewards`` (B,),
``next_observations`` (B, obs), ``terminals`` (B,) with 1.0 for true terminations; a learner
may ask for more (Cal-QL's ``returns_to_go``, SUNRISE's ``masks``)."""


@dataclasses.dataclass(frozen=True, eq=False)
class Learner:
    """What a loop needs from a learner; every function is pure (no jit: the transforms below
    jit them). Hashable by identity, so it can be a static argument."""

    name: str
    """The name written into checkpoints and config.json (``learner``)."""
    config_type: type
    """The learner's config dataclass (frozen; the same field names across learners)."""
    state_type: type
    """The learner's state pytree."""
    create: Callable[..., Any]
    """(key, observation_dim, action_dim, config) -> a fresh state."""
    update: Callable[..., tuple[Any, dict]]
    """(state, batch, key, config) -> (state, info); info holds scalar metrics and ``finite``."""
    eval_action: Callable[..., jax.Array]
    """(state, observation) -> the deterministic evaluation action."""
    explore: Callable[..., jax.Array]
    """(state, observation (obs,), key, head, config) -> the data-collecting action (act,);
    ``head`` is the member Bootstrapped DQN follows in this episode."""
    diagnostics: Callable[..., dict]
    """(state, batch) -> mean Q(s, a_data), ensemble std, distance of π's action to the data's."""
    switch: Callable[..., Any]
    """(state, online_config, optimizers: "restore" | "reset") -> the online learner's state."""
    legacy_defaults: dict[str, Any] = dataclasses.field(default_factory=dict)
    """Values of config fields added after configs were first saved (for files without them)."""
    extra_keys: Callable[[Any], tuple[str, ...]] = lambda config: ()
    """Batch keys beyond the five of ``Batch`` that :attr:`update` reads with this config
    (``returns_to_go``: the loops compute it for the dataset and for each online episode)."""
    num_masks: Callable[[Any], int] = lambda config: 0
    """Bootstrap masks stored per transition (SUNRISE's; 0 without)."""
    replay: Callable[[Any], str] = lambda config: "uniform"
    """How the online loop draws this config's batches: "uniform" (with ``offline_ratio``), or
    "balanced" (Balanced Replay's priorities over dataset and online data, ``enoto.balanced_replay``;
    the update then also reads ``ratio_*`` batches and returns ``priorities``)."""
    prepare: Callable[[Any, Any], Any] = lambda config, dataset: config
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

    @property
    def dtype(self):
        return jnp.bfloat16 if self.compute_dtype == "bfloat16" else jnp.float32

    def validate_common(self) -> None:
        """Raise ValueError naming the field when a shared setting cannot work, or when a field
        typed as a ``Literal`` holds none of its choices (every learner's choice lists checked
        from their one declaration)."""
        hints = typing.get_type_hints(type(self))
        for field in dataclasses.fields(self):
            choices = typing.get_args(hints[field.name]) if typing.get_origin(hints[field.name]) is Literal else None
            if choices and getattr(self, field.name) not in choices:
                raise ValueError(f"{field.name} {getattr(self, field.name)!r}: expected one of {list(choices)}")
        if self.num_critics < 1:
            raise ValueError(f"num_critics must be at least 1, got {self.num_critics}")
        if not 0 < self.tau <= 1 or not 0 <= self.discount <= 1 or self.batch_size < 1:
            raise ValueError("tau must be in (0, 1], discount in [0, 1] and batch_size >= 1")


LEARNERS: dict[str, Learner] = {}


def register(learner: Learner) -> Learner:
    LEARNERS[learner.name] = learner
    return learner


def _load_all() -> None:
    from enoto.agents import awac, br, iql, lapo, pex, sacn  # noqa: F401  (each module registers its learner)


def get(name: str) -> Learner:
    _load_all()
    if name not in LEARNERS:
        raise KeyError(f"unknown learner {name!r}; expected one of {', '.join(sorted(LEARNERS))}")
    return LEARNERS[name]


def learner_for(obj: Any) -> Learner:
    """The learner of a config or of a state (stacked over seeds or not); the exact type decides,
    so a learner whose config extends another's (PEX's of IQL's) is told apart."""
    _load_all()
    for learner in LEARNERS.values():
        if type(obj) in (learner.config_type, learner.state_type):
            return learner
    raise TypeError(f"no learner owns objects of type {type(obj).__name__}")


# ---------------------------------------------------------------------------------------------
# Several seeds in one process: the same pure functions vmapped over a leading seed axis.


def stack(states: list[Any]) -> Any:
    """K states -> one state whose arrays have a leading axis K (the first state's static parts,
    apply functions and optimisers, which equal configs make interchangeable)."""
    treedef = jax.tree_util.tree_structure(states[0])
    per_state = [jax.tree_util.tree_leaves(s) for s in states]
    return jax.tree_util.tree_unflatten(treedef, [jnp.stack(xs) for xs in zip(*per_state)])


def unstack(states: Any, index: int) -> Any:
    return jax.tree_util.tree_map(lambda x: x[index], states)


def _update_many(learner: Learner, state: Any, data: Batch, key: jax.Array, config: Any, num_steps: int):
    size = data["rewards"].shape[0]

    def body(state, step_key):
        k_idx, k_update = jax.random.split(step_key)
        idx = jax.random.randint(k_idx, (config.batch_size,), 0, size)
        return learner.update(state, jax.tree_util.tree_map(lambda x: x[idx], data), k_update, config)

    state, infos = jax.lax.scan(body, state, jax.random.split(key, num_steps))
    info = {k: jnp.mean(v) for k, v in infos.items() if k != "finite"}
    info["finite"] = jnp.all(infos["finite"])
    return state, info


@functools.partial(jax.jit, static_argnames=("learner", "config", "num_steps"))
def update_many(learner: Learner, state: Any, data: Batch, key: jax.Array, config: Any, num_steps: int):
    """``num_steps`` updates fused in one ``lax.scan``, each on a batch drawn uniformly (with
    replacement) from the device-resident arrays ``data``. Returns the mean of each metric and
    whether every step stayed finite."""
    return _update_many(learner, state, data, key, config, num_steps)


@functools.partial(jax.jit, static_argnames=("learner", "config", "num_steps"))
def update_many_seeds(learner: Learner, states: Any, data: Batch, keys: jax.Array, config: Any, num_steps: int):
    """:func:`update_many` for K seeds sharing one dataset: states and keys carry axis K."""
    return jax.vmap(lambda s, k: _update_many(learner, s, data, k, config, num_steps))(states, keys)


@functools.partial(jax.jit, static_argnames=("learner", "config"))
def update_seeds(learner: Learner, states: Any, batches: Batch, keys: jax.Array, config: Any):
    """One update for K seeds at once: states, batches and keys carry a leading axis K."""
    return jax.vmap(lambda s, b, k: learner.update(s, b, k, config))(states, batches, keys)


@functools.partial(jax.jit, static_argnames=("learner", "config"))
def explore_actions(learner: Learner, states: Any, observations: jax.Array, keys: jax.Array, heads: jax.Array,
                    config: Any):
    """Exploration actions for K seeds: observations (K, obs), keys (K,), heads (K,) -> (K, act)."""
    return jax.vmap(lambda s, o, k, h: learner.explore(s, o, k, h, config))(states, observations, keys, heads)


fold_in_seeds = jax.vmap(jax.random.fold_in, in_axes=(0, None))
"""(K,) keys and one integer -> the (K,) keys fold_in(keys[k], data): a step's keys for K seeds."""


@functools.partial(jax.jit, static_argnames=("learner", "config", "explore"), donate_argnames=("states",))
def update_and_explore_seeds(learner: Learner, states: Any, batches: Batch, base_keys: jax.Array, step: jax.Array,
                             u: int, observations: jax.Array, heads: jax.Array, config: Any, explore: bool = True):
    """The online loop's update ``u`` of environment step ``step`` for K seeds and, when
    ``explore``, the exploring actions of step ``step + 1`` from the updated states: one call and
    one transfer back per step instead of an acting call, an update call and the key derivations
    between them. Keys are the loop's: step t acts with fold_in(base, t) and its update u uses
    fold_in(fold_in(base, t), 1000 + u). Returns (states, info, actions or None)."""
    update_keys = fold_in_seeds(fold_in_seeds(base_keys, step), 1000 + u)
    states, info = jax.vmap(lambda s, b, k: learner.update(s, b, k, config))(states, batches, update_keys)
    if not explore:
        return states, info, None
    act_keys = fold_in_seeds(base_keys, step + 1)
    actions = jax.vmap(lambda s, o, k, h: learner.explore(s, o, k, h, config))(states, observations, act_keys, heads)
    return states, info, actions


@functools.partial(jax.jit, static_argnames="learner")
def diagnostics_seeds(learner: Learner, states: Any, batches: Batch) -> dict:
    """The learner's diagnostics for K stacked seeds, each on its own (stacked) dataset batch."""
    return jax.vmap(learner.diagnostics)(states, batches)


@functools.partial(jax.jit, static_argnames="learner")
def _eval_action(learner: Learner, state: Any, observation: jax.Array) -> jax.Array:
    return learner.eval_action(state, observation)


def eval_action(state: Any, observation: jax.Array) -> jax.Array:
    """The deterministic evaluation action of any learner's state; observation (obs,) or (B, obs)."""
    return _eval_action(learner_for(state), state, observation)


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
    """Evaluation action of a learner whose actor returns (mean, log σ) of an unsquashed
    Gaussian around tanh(m(s)) (IQL, AWAC): the mean. (obs,) or (B, obs)."""
    return state.actor.apply_fn(state.actor.params, observation)[0]


def gaussian_explore(state: Any, observation: jax.Array, key: jax.Array, head: jax.Array, config: Any) -> jax.Array:
    """Exploration of the same learners: a ~ N(mean, σ²) clipped to [−1, 1] (their codes' rule)."""
    del head, config
    mean, log_std = state.actor.apply_fn(state.actor.params, observation)
    return jnp.clip(mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape), -1.0, 1.0)
