"""AWAC: advantage-weighted actor-critic (Nair et al., 2020), offline and online with the same
losses (docs/algorithms.md, "AWAC"). The paper's AWAC baseline, the d3rlpy 1.x fork of E2O's
repository (``d3rlpy_new/d3rlpy/algos/awac.py``, ``torch/awac_impl.py``).

With two critics Q_i, targets Q̄_i and π = tanh(N(m(s), σ²)) with a state-independent σ:
    critics:  L_Q = Σ_i mean_b (Q_i(s, a) − y)²,
              y = r̃ + γ (1 − d) min_i Q̄_i(s', a'),  a' = tanh(m(s') + σ ε)
    actor:    L_π = −Σ_b w_b log π(a_b|s_b),  w = B · softmax_b(A / λ),
              A = min_i Q_i(s, a) − V(s),  V(s) = mean_j min_i Q_i(s, a_j),  a_j = tanh(m(s) + σ ε_j)
then Q̄ ← τ Q + (1 − τ) Q̄, with r̃ = r + reward_shift. log π(a|s) is the squashed Gaussian's
density at u = atanh(clip(a, ±(1 − 10⁻⁶))), its tanh Jacobian included. The fork builds AWAC on
its SAC with a fixed temperature 10⁻²⁰, so y's entropy term is 10⁻²⁰ log π: enoto drops it. A
and V use the critics just updated; the weights have no exponent clip.

Defaults are the fork's: λ = 1, one action sample for V, Adam 3e-4 for actor and critics with
torch Adam's coupled L2 1e-4 on the actor (``weight_decay``) against the summed loss, batch 1024,
log σ = −6 + 6 sigmoid(p) (initially −3). d3rlpy 2.8.1's AWAC, which enoto's parity checks run
against, stays as options: ``policy_distribution="gaussian"`` (π = N(tanh m(s), σ²), log π at a,
V's actions clipped to [−1, 1]) with ``backup="soft"`` (its target's temperature is exp(0) = 1:
y subtracts log π̃(a'|s')). The official rlkit code's: ``policy_distribution="gaussian"``,
``backup="plain"`` (a' ~ π(·|s') unclipped, no entropy term), ``actor_loss_reduction="mean"``
(the loss divided by B, so the same L2 weighs B times more), ``clip_value_actions=False``,
``awac_lambda=2`` (its MuJoCo sweep).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import flax.struct
import jax
import jax.numpy as jnp
import optax
from flax.training.train_state import TrainState

from enoto.agents.base import (
    Batch,
    ConfigBase,
    Learner,
    all_finite,
    ensemble_diagnostics,
    gaussian_explore,
    gaussian_mean_action,
    keep_networks,
    soft_update,
)
from enoto.ensemble.networks import (
    MLP,
    EnsembleCritic,
    GaussianActor,
    gaussian_log_prob,
    tanh_gaussian_log_prob,
    tanh_gaussian_sample,
)


@dataclasses.dataclass(frozen=True)
class AWACConfig(ConfigBase):
    """Hyperparameters of AWAC; defaults are E2O's d3rlpy 1.x fork's and the paper's table."""

    num_critics: int = 2
    """N, the number of Q-networks (their minimum gives the target, A and V)."""
    hidden_dims: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the critics (and of the actor unless ``actor_hidden_dims``)."""
    actor_hidden_dims: tuple[int, ...] | None = None
    """Hidden layer widths of the actor; None means ``hidden_dims`` (rlkit: 4 × 256 for the actor only)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the critics."""
    actor_weight_decay: float = 1e-4
    """L2 penalty on the actor's parameters added to its gradient (torch Adam's weight_decay)."""
    batch_size: int = 1024
    """Transitions per gradient step (the paper's table and d3rlpy: 1024)."""
    awac_lambda: float = 1.0
    """λ of the weights B · softmax_b(A / λ) (d3rlpy's default and scripts: 1; rlkit's MuJoCo sweep: 2)."""
    num_value_samples: int = 1
    """Actions drawn from π(·|s) for V(s)."""
    policy_distribution: Literal["tanh_gaussian", "gaussian"] = "tanh_gaussian"
    """π(a|s): tanh_gaussian (E2O's fork: a = tanh(m(s) + σ ε); log π of a dataset action at
    atanh(clip(a, ±(1 − 10⁻⁶))) with the tanh Jacobian; V's actions and exploration squashed samples)
    or gaussian (d3rlpy 2.x and rlkit: N(tanh m(s), σ²), log π at a, V's actions clipped per
    ``clip_value_actions``, exploration clipped to [−1, 1])."""
    backup: Literal["squashed", "soft", "plain"] = "squashed"
    """Critic target: squashed (E2O's fork: a' = tanh(m(s') + σ ε), no entropy term, its temperature
    being 10⁻²⁰), soft (d3rlpy 2.x: the same a', y subtracts log π̃(a'|s') of the squashed Gaussian
    at temperature 1) or plain (rlkit: a' ~ N(tanh m(s'), σ²) unclipped, no entropy term)."""
    actor_loss_reduction: Literal["sum", "mean"] = "sum"
    """The actor loss over the batch, weights w = B · softmax: sum (d3rlpy) or mean (rlkit, 1/B of it)."""
    clip_value_actions: bool = True
    """With ``policy_distribution="gaussian"``: clip the actions drawn for V(s) to [−1, 1] (d3rlpy
    2.x's Gaussian sample) or not (rlkit). A squashed sample needs no clip."""
    reward_shift: float = 0.0
    """Added to every reward, offline and online (d3rlpy's AntMaze script: −1)."""
    log_std_min: float = -6.0
    """Lower bound of the actor's log σ."""
    log_std_max: float = 0.0
    """Upper bound of the actor's log σ."""
    log_std_parameterization: Literal["clip", "sigmoid"] = "sigmoid"
    """sigmoid (d3rlpy and rlkit: log σ = min + sigmoid(p) (max − min), one p per action) or clip."""

    def validate(self) -> None:
        """Raise ValueError naming the field when a setting cannot work."""
        self.validate_common()
        if self.num_value_samples < 1:
            raise ValueError(f"num_value_samples must be at least 1, got {self.num_value_samples}")
        if self.awac_lambda <= 0:
            raise ValueError(f"awac_lambda must be positive, got {self.awac_lambda}")


class AWACState(flax.struct.PyTreeNode):
    """Everything an AWAC update changes."""

    actor: TrainState
    critic: TrainState
    target_critic_params: Any
    step: jax.Array
    observation_dim: int = flax.struct.field(pytree_node=False, default=0)
    action_dim: int = flax.struct.field(pytree_node=False, default=0)


def create_agent(key: jax.Array, observation_dim: int, action_dim: int, config: AWACConfig) -> AWACState:
    """Fresh networks and optimisers; target critics start equal to the critics."""
    config.validate()
    actor = GaussianActor(
        action_dim,
        config.actor_hidden_dims or config.hidden_dims,
        config.log_std_min,
        config.log_std_max,
        config.log_std_parameterization,
        config.dtype,
    )
    critic = EnsembleCritic(config.num_critics, config.hidden_dims, config.dtype)
    k_actor, k_critic = jax.random.split(key)
    obs = jnp.zeros((1, observation_dim), jnp.float32)
    critic_params = critic.init(k_critic, obs, jnp.zeros((1, action_dim), jnp.float32))
    actor_tx = optax.chain(optax.add_decayed_weights(config.actor_weight_decay), optax.adam(config.actor_lr))
    return AWACState(
        actor=TrainState.create(apply_fn=actor.apply, params=actor.init(k_actor, obs), tx=actor_tx),
        critic=TrainState.create(apply_fn=critic.apply, params=critic_params, tx=optax.adam(config.critic_lr)),
        target_critic_params=critic_params,
        step=jnp.zeros((), jnp.int32),
        observation_dim=observation_dim,
        action_dim=action_dim,
    )


def pre_tanh_mean(actor: TrainState, params: Any, observations: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(m(s), log σ): the actor's mean before its tanh (the output of GaussianActor's MLP, whose
    tanh is the policy's mean) and its log σ, for the tanh-squashed Gaussian around m(s)."""
    (_, log_std), captured = actor.apply_fn(
        params, observations, mutable=["intermediates"], capture_intermediates=lambda module, _: isinstance(module, MLP)
    )
    return captured["intermediates"]["MLP_0"]["__call__"][0].astype(jnp.float32), log_std


# ---------------------------------------------------------------------------------------------
# Losses: module-level pure functions with explicit arguments.


def awac_weights(advantage: jax.Array, awac_lambda: float) -> jax.Array:
    """B · softmax_b(A / λ), stop-gradient: (B,) -> (B,), mean 1 (d3rlpy's and rlkit's scale)."""
    return jax.lax.stop_gradient(jax.nn.softmax(advantage / awac_lambda) * advantage.shape[0])


def awac_actor_loss(log_prob: jax.Array, weights: jax.Array, reduction: str = "sum") -> jax.Array:
    """−Σ_b w_b log π(a_b|s_b) (d3rlpy), or its mean over the batch (rlkit): (B,), (B,) -> ()."""
    weighted = -weights * log_prob
    return jnp.sum(weighted) if reduction == "sum" else jnp.mean(weighted)


def critic_loss(q_pred: jax.Array, target: jax.Array) -> jax.Array:
    """Σ_i mean_b (Q_i(s, a) − y)²: q_pred (N, B), target (B,) -> ()."""
    return jnp.sum(jnp.mean((q_pred - target[None]) ** 2, axis=1))


def next_value(state: AWACState, next_obs: jax.Array, key: jax.Array, backup: str) -> tuple[jax.Array, jax.Array]:
    """(min_i Q̄_i(s', a') − log π̃(a'|s'), log π̃(a'|s')) for the soft backup, a' = tanh(m(s') + σ ε);
    (min_i Q̄_i(s', a'), 0) for the squashed one (the same a') and the plain one (a' = tanh m(s') + σ ε
    unclipped). (B, obs) -> (B,), (B,)."""
    if backup in ("soft", "squashed"):
        raw_mean, log_std = pre_tanh_mean(state.actor, state.actor.params, next_obs)
        next_actions, log_prob = tanh_gaussian_sample(key, raw_mean, log_std)
        log_prob = log_prob if backup == "soft" else jnp.zeros_like(log_prob)
    else:
        mean, log_std = state.actor.apply_fn(state.actor.params, next_obs)
        next_actions = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
        log_prob = jnp.zeros(mean.shape[:-1])
    q_next = jnp.min(state.critic.apply_fn(state.target_critic_params, next_obs, next_actions), axis=0)
    return q_next - log_prob, log_prob


def policy_actions(actor: TrainState, params: Any, obs: jax.Array, noise: jax.Array, config: AWACConfig) -> jax.Array:
    """Samples of π(·|s) for the noise ε: tanh(m(s) + σ ε) for the tanh Gaussian; tanh m(s) + σ ε
    for the Gaussian, clipped to [−1, 1] when ``clip_value_actions``. (B, obs), (..., B, act) -> (..., B, act)."""
    if config.policy_distribution == "tanh_gaussian":
        raw_mean, log_std = pre_tanh_mean(actor, params, obs)
        return jnp.tanh(raw_mean + jnp.exp(log_std) * noise)
    mean, log_std = actor.apply_fn(params, obs)
    sampled = mean + jnp.exp(log_std) * noise
    return jnp.clip(sampled, -1.0, 1.0) if config.clip_value_actions else sampled


def state_value(critic: TrainState, actions: jax.Array, obs: jax.Array) -> jax.Array:
    """V(s) = mean_j min_i Q_i(s, a_j) over the k sampled actions a_j: (k, B, act), (B, obs) -> (B,)."""
    k = actions.shape[0]
    obs_k = jnp.broadcast_to(obs, (k, *obs.shape)).reshape(-1, obs.shape[-1])
    q_sampled = critic.apply_fn(critic.params, obs_k, actions.reshape(-1, actions.shape[-1]))  # (N, k B)
    return jnp.mean(jnp.min(q_sampled, axis=0).reshape(k, -1), axis=0)


def actor_log_prob(actor: TrainState, params: Any, obs: jax.Array, actions: jax.Array, config: AWACConfig) -> jax.Array:
    """log π(a|s) of dataset actions under ``policy_distribution``: (B, obs), (B, act) -> (B,)."""
    if config.policy_distribution == "tanh_gaussian":
        raw_mean, log_std = pre_tanh_mean(actor, params, obs)
        return tanh_gaussian_log_prob(actions, raw_mean, log_std)
    mean, log_std = actor.apply_fn(params, obs)
    return gaussian_log_prob(actions, mean, log_std)


# ---------------------------------------------------------------------------------------------
# The update.


def bellman_target(state: AWACState, batch: Batch, key: jax.Array, config: AWACConfig) -> tuple[jax.Array, jax.Array]:
    """y = r + c + γ (1 − d) V̄(s') per row, V̄ the target critics' ``next_value`` (c the reward
    shift), and log π̃(a'|s'): (B,), (B,), without gradient."""
    q_next, next_log_prob = next_value(state, batch["next_observations"], key, config.backup)
    rewards = batch["rewards"] + config.reward_shift
    return jax.lax.stop_gradient(rewards + config.discount * (1.0 - batch["terminals"]) * q_next), next_log_prob


def update(state: AWACState, batch: Batch, key: jax.Array, config: AWACConfig) -> tuple[AWACState, dict]:
    """One critic step, then one actor step against the updated critics, then the target update
    (d3rlpy's ``DDPGBaseImpl.inner_update`` order)."""
    k_next, k_value = jax.random.split(key)
    obs, actions = batch["observations"], batch["actions"]
    y, next_log_prob = bellman_target(state, batch, k_next, config)

    def critic_loss_fn(params):
        q = state.critic.apply_fn(params, obs, actions)  # (N, B)
        return critic_loss(q, y), q

    (q_loss, q_pred), q_grads = jax.value_and_grad(critic_loss_fn, has_aux=True)(state.critic.params)
    critic = state.critic.apply_gradients(grads=q_grads)

    # Advantage with the updated critics; V from num_value_samples actions of π(·|s).
    noise = jax.random.normal(k_value, (config.num_value_samples, *actions.shape))  # (k, B, act)
    value = state_value(critic, policy_actions(state.actor, state.actor.params, obs, noise, config), obs)
    advantage = jnp.min(critic.apply_fn(critic.params, obs, actions), axis=0) - value  # (B,)
    weights = awac_weights(advantage, config.awac_lambda)

    def actor_loss_fn(params):
        log_prob = actor_log_prob(state.actor, params, obs, actions, config)
        return awac_actor_loss(log_prob, weights, config.actor_loss_reduction)

    a_loss, a_grads = jax.value_and_grad(actor_loss_fn)(state.actor.params)
    actor = state.actor.apply_gradients(grads=a_grads)

    new_state = state.replace(
        actor=actor,
        critic=critic,
        step=state.step + 1,
        target_critic_params=soft_update(critic.params, state.target_critic_params, config.tau),
    )
    info = {
        "critic_loss": q_loss,
        "actor_loss": a_loss,
        "q_pred": jnp.mean(q_pred),
        "target_q": jnp.mean(y),
        "value": jnp.mean(value),
        "advantage": jnp.mean(advantage),
        "awac_weight_max": jnp.max(weights),
        "next_log_prob": jnp.mean(next_log_prob),
        "finite": all_finite(q_loss, a_loss, critic.params, actor.params),
    }
    return new_state, info


# ---------------------------------------------------------------------------------------------
# Acting, diagnostics, the switch.


def explore(state: AWACState, observation: jax.Array, key: jax.Array, head: jax.Array, config: AWACConfig) -> jax.Array:
    """An online action a ~ π(·|s): tanh(m(s) + σ ε) (the fork's squashed sample) or, for the
    Gaussian, tanh m(s) + σ ε clipped to [−1, 1] (d3rlpy 2.x's and rlkit's rule)."""
    if config.policy_distribution == "gaussian":
        return gaussian_explore(state, observation, key, head, config)
    noise = jax.random.normal(key, (*observation.shape[:-1], state.action_dim))
    return policy_actions(state.actor, state.actor.params, observation, noise, config)


def diagnostics(state: AWACState, batch: Batch) -> dict:
    q = state.critic.apply_fn(state.critic.params, batch["observations"], batch["actions"])  # (N, B)
    return ensemble_diagnostics(q, gaussian_mean_action(state, batch["observations"]), batch["actions"])


def switch_to_online(state: AWACState, online: AWACConfig, optimizers: str = "restore") -> AWACState:
    """Offline → online: actor, critics and target critics kept, trained on with the same losses;
    ``optimizers`` restores or resets the Adam states (d3rlpy's ``fit_online`` goes on with the
    same learner, so ``restore``)."""
    return keep_networks(create_agent, state, online, optimizers)


LEARNER = Learner(
    name="awac",
    config_type=AWACConfig,
    state_type=AWACState,
    create=create_agent,
    update=update,
    eval_action=gaussian_mean_action,
    explore=explore,
    diagnostics=diagnostics,
    switch=switch_to_online,
)
