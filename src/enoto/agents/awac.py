"""AWAC: advantage-weighted actor-critic (Nair et al., 2020), offline and online with the same
losses (docs/algorithms.md, "AWAC"). The paper's AWAC baseline, which it takes from d3rlpy.

With two critics Q_i, targets Q̄_i and π a Gaussian N(tanh m(s), σ²) with a state-independent σ:
    critics:  L_Q = Σ_i mean_b (Q_i(s, a) − y)²,
              y = r̃ + γ (1 − d) [min_i Q̄_i(s', a') − log π̃(a'|s')],  a' = tanh(m(s') + σ ε)
    actor:    L_π = −Σ_b w_b log π(a_b|s_b),  w = B · softmax_b(A / λ),
              A = min_i Q_i(s, a) − V(s),  V(s) = mean_j min_i Q_i(s, a_j),  a_j = clip(a ~ π(·|s), −1, 1)
then Q̄ ← τ Q + (1 − τ) Q̄, with r̃ = r + reward_shift. π̃ is the tanh-squashed Gaussian around
m(s') (d3rlpy's AWAC inherits SAC's target with a fixed temperature 1); A and V use the critics
just updated; the weights have no exponent clip.

Defaults are d3rlpy 2.8.1's (``algos/qlearning/awac.py``, ``torch/awac_impl.py``) and its
reproduction scripts': λ = 1, one action sample for V, Adam 3e-4 for actor and critics with
torch Adam's coupled L2 1e-4 on the actor (``weight_decay``) against the summed loss, batch 1024,
log σ = −6 + 6 sigmoid(p) (initially −3). The official rlkit code's variant stays as options:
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
from enoto.ensemble.networks import MLP, EnsembleCritic, GaussianActor, gaussian_log_prob, tanh_gaussian_sample


@dataclasses.dataclass(frozen=True)
class AWACConfig(ConfigBase):
    """Hyperparameters of AWAC; defaults are d3rlpy 2.8.1's and the paper's table."""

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
    backup: Literal["soft", "plain"] = "soft"
    """Critic target: soft (d3rlpy: a' = tanh(m(s') + σ ε), y subtracts log π̃(a'|s') of the squashed
    Gaussian at temperature 1) or plain (rlkit: a' ~ N(tanh m(s'), σ²) unclipped, no entropy term)."""
    actor_loss_reduction: Literal["sum", "mean"] = "sum"
    """The actor loss over the batch, weights w = B · softmax: sum (d3rlpy) or mean (rlkit, 1/B of it)."""
    clip_value_actions: bool = True
    """Clip the actions drawn for V(s) to [−1, 1] (d3rlpy's Gaussian sample) or not (rlkit)."""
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
    tanh is the policy's mean) and its log σ, for the squashed Gaussian of the soft target."""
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
    (min_i Q̄_i(s', a'), 0) for the plain one, a' = tanh m(s') + σ ε unclipped. (B, obs) -> (B,), (B,)."""
    if backup == "soft":
        raw_mean, log_std = pre_tanh_mean(state.actor, state.actor.params, next_obs)
        next_actions, log_prob = tanh_gaussian_sample(key, raw_mean, log_std)
    else:
        mean, log_std = state.actor.apply_fn(state.actor.params, next_obs)
        next_actions = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
        log_prob = jnp.zeros(mean.shape[:-1])
    q_next = jnp.min(state.critic.apply_fn(state.target_critic_params, next_obs, next_actions), axis=0)
    return q_next - log_prob, log_prob


def state_value(
    critic: TrainState,
    mean: jax.Array,
    log_std: jax.Array,
    obs: jax.Array,
    key: jax.Array,
    num_samples: int,
    clip: bool,
) -> jax.Array:
    """V(s) = mean_j min_i Q_i(s, a_j), a_j = mean + σ ε_j (clipped to [−1, 1] when ``clip``), j < k.
    Shapes: mean, log_std (B, act), obs (B, obs) -> (B,)."""
    sampled = mean[None] + jnp.exp(log_std)[None] * jax.random.normal(key, (num_samples, *mean.shape))
    sampled = jnp.clip(sampled, -1.0, 1.0) if clip else sampled  # (k, B, act)
    obs_k = jnp.broadcast_to(obs, (num_samples, *obs.shape)).reshape(-1, obs.shape[-1])
    q_sampled = critic.apply_fn(critic.params, obs_k, sampled.reshape(-1, sampled.shape[-1]))  # (N, k B)
    return jnp.mean(jnp.min(q_sampled, axis=0).reshape(num_samples, -1), axis=0)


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
    mean, log_std = state.actor.apply_fn(state.actor.params, obs)
    value = state_value(critic, mean, log_std, obs, k_value, config.num_value_samples, config.clip_value_actions)
    advantage = jnp.min(critic.apply_fn(critic.params, obs, actions), axis=0) - value  # (B,)
    weights = awac_weights(advantage, config.awac_lambda)

    def actor_loss_fn(params):
        m, ls = state.actor.apply_fn(params, obs)
        return awac_actor_loss(gaussian_log_prob(actions, m, ls), weights, config.actor_loss_reduction)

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
    explore=gaussian_explore,
    diagnostics=diagnostics,
    switch=switch_to_online,
)
