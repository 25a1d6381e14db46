"""The registry of learners and the transforms the loops call (docs/architecture.md).

A learner is a module under ``enoto.agents`` that reads top to bottom (its config dataclass, its
state pytree, its losses as module-level pure functions, its update and its acting rules) and
ends with one :class:`~enoto.agents.base.Learner` record ``LEARNER`` of those pure functions;
the registry finds every such module in the package, so adding a learner is adding its file.
The training loops, the switch, checkpoints, sweeps, the API and the CLI speak only to that
record, through the transforms below, which build every jitted variant once for all learners:

- ``update``: one update of one state (dataset generation's behaviour SAC);
- ``update_seeds``: one update for K seeds at once (vmapped over a leading seed axis);
- ``update_many_seeds``: ``num_steps`` updates fused in one ``lax.scan`` per seed, each on a
  batch drawn uniformly from device-resident data, vmapped over seeds;
- ``explore_actions`` / ``eval_action``: acting for K seeds, and the deterministic policy;
- ``update_and_explore_seeds``: the online loop's step, one update and the next step's
  exploring actions from the updated state in one call;
- ``diagnostics_seeds``: the paper's Fig. 1 quantities on a fixed dataset batch.

A learner's state and config types identify it: :func:`learner_for` takes either. The learner
modules import ``enoto.agents.base``, never this module, so the package has no import cycle.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import pkgutil
from typing import Any

import jax
import jax.numpy as jnp

import enoto.agents
from enoto.agents.base import (  # noqa: F401  (the helpers every host reads from here, re-exported)
    Batch,
    ConfigBase,
    Learner,
    all_finite,
    carry_train_state,
    ensemble_diagnostics,
    gaussian_explore,
    gaussian_mean_action,
    keep_networks,
    key_from,
    soft_update,
    stack,
    unstack,
)
from enoto.errors import EnotoError

NOT_LEARNERS = ("base", "learner")
"""Modules of ``enoto.agents`` that hold no learner."""


@functools.cache
def all_learners() -> dict[str, Learner]:
    """name -> Learner for every module of ``enoto.agents`` that ends with a ``LEARNER`` record."""
    found = {}
    for info in sorted(pkgutil.iter_modules(enoto.agents.__path__), key=lambda m: m.name):
        if info.name in NOT_LEARNERS:
            continue
        record = getattr(importlib.import_module(f"enoto.agents.{info.name}"), "LEARNER", None)
        if isinstance(record, Learner):
            found[record.name] = record
    return found


def get(name: str) -> Learner:
    learners = all_learners()
    if name not in learners:
        raise KeyError(f"unknown learner {name!r}; expected one of {', '.join(sorted(learners))}")
    return learners[name]


def learner_for(obj: Any) -> Learner:
    """The learner of a config or of a state (stacked over seeds or not); the exact type decides,
    so a learner whose config extends another's (PEX's of IQL's) is told apart."""
    for learner in all_learners().values():
        if type(obj) in (learner.config_type, learner.state_type):
            return learner
    raise TypeError(f"no learner owns objects of type {type(obj).__name__}")


# ---------------------------------------------------------------------------------------------
# Several seeds in one process: the same pure functions vmapped over a leading seed axis.


def _update_many(
    learner: Learner, state: Any, data: Batch, key: jax.Array, config: Any, num_steps: int, first_step: Any = 0
):
    size = data["rewards"].shape[0]

    def body(state, step_key):
        k_idx, k_update = jax.random.split(step_key)
        idx = jax.random.randint(k_idx, (config.batch_size,), 0, size)
        return learner.update(state, jax.tree_util.tree_map(lambda x: x[idx], data), k_update, config)

    # update t of the run: fold_in(key, t), however the run is cut into chunks
    step_keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, first_step + jnp.arange(num_steps))
    state, infos = jax.lax.scan(body, state, step_keys)
    info = {k: jnp.mean(v) for k, v in infos.items() if k != "finite"}
    info["finite"] = jnp.all(infos["finite"])
    return state, info


@functools.partial(jax.jit, static_argnames=("learner", "config", "num_steps"))
def update_many(
    learner: Learner, state: Any, data: Batch, key: jax.Array, config: Any, num_steps: int, first_step: Any = 0
):
    """``num_steps`` updates fused in one ``lax.scan``, each on a batch drawn uniformly (with
    replacement) from the device-resident arrays ``data``. Update i draws its batch and noise
    from ``fold_in(key, first_step + i)``, so a run cut into chunks at any places (log and
    evaluation intervals) makes the same updates. Returns the mean of each metric and whether
    every step stayed finite."""
    return _update_many(learner, state, data, key, config, num_steps, first_step)


@functools.partial(jax.jit, static_argnames=("learner", "config", "num_steps"))
def update_many_seeds(
    learner: Learner, states: Any, data: Batch, keys: jax.Array, config: Any, num_steps: int, first_step: Any = 0
):
    """:func:`update_many` for K seeds sharing one dataset: states and keys carry axis K."""
    return jax.vmap(lambda s, k: _update_many(learner, s, data, k, config, num_steps, first_step))(states, keys)


@functools.partial(jax.jit, static_argnames=("learner", "config"))
def update(learner: Learner, state: Any, batch: Batch, key: jax.Array, config: Any):
    """One update of one state: ``learner.update`` jitted."""
    return learner.update(state, batch, key, config)


@functools.partial(jax.jit, static_argnames=("learner", "config"))
def update_seeds(learner: Learner, states: Any, batches: Batch, keys: jax.Array, config: Any):
    """One update for K seeds at once: states, batches and keys carry a leading axis K."""
    return jax.vmap(lambda s, b, k: learner.update(s, b, k, config))(states, batches, keys)


@functools.partial(jax.jit, static_argnames=("learner", "config"))
def explore_actions(
    learner: Learner, states: Any, observations: jax.Array, keys: jax.Array, heads: jax.Array, config: Any
):
    """Exploration actions for K seeds: observations (K, obs), keys (K,), heads (K,) -> (K, act)."""
    return jax.vmap(lambda s, o, k, h: learner.explore(s, o, k, h, config))(states, observations, keys, heads)


fold_in_seeds = jax.jit(jax.vmap(jax.random.fold_in, in_axes=(0, None)))
"""(K,) keys and one integer -> the (K,) keys fold_in(keys[k], data): a step's keys for K seeds.
Jitted, so that a call from the host costs microseconds, not a trace of the vmap (about 3 ms a
call measured; ``enoto bench --fused 1`` calls it once per update)."""


@functools.partial(jax.jit, static_argnames=("learner", "config", "explore"), donate_argnames=("states",))
def update_and_explore_seeds(
    learner: Learner,
    states: Any,
    batches: Batch,
    base_keys: jax.Array,
    step: jax.Array,
    u: int,
    observations: jax.Array,
    heads: jax.Array,
    config: Any,
    explore: bool = True,
):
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


def config_from_dict(cfg: dict[str, Any], source: str = "config", learner: str = "sacn") -> Any:
    """A learner's config from its current-format dict (a file's goes through
    :mod:`enoto.run.migration` first, which :func:`read_meta` and ``RunFolder`` do)."""
    try:
        owner = get(learner)
    except KeyError as e:
        raise EnotoError(f"{source}: {e.args[0]}; written by a newer enoto?") from None
    known = {f.name for f in dataclasses.fields(owner.config_type)}
    unknown = sorted(set(cfg) - known)
    if unknown:
        raise EnotoError(
            f"{source}: unknown learner setting(s) {', '.join(unknown)} for {learner}; written by a newer enoto?"
        )
    return owner.config_type(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()})
