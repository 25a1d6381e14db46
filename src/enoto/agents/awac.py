"""AWAC: advantage-weighted actor-critic (Nair et al., 2020), offline and online with the same
losses (docs/algorithms.md, "AWAC"). The paper's AWAC baseline.

With two critics Q_i, targets Q̄_i and π a Gaussian around tanh(m(s)):
    critics:  L_Q = Σ_i mean_b (Q_i(s, a) − y)²,  y = r + γ (1 − d) min_i Q̄_i(s', a'),  a' ~ π(·|s')
    actor:    L_π = −Σ_b softmax_b(A / λ) · log π(a_b|s_b),
              A = min_i Q_i(s, a) − V(s),  V(s) = mean_j min_i Q_i(s, a_j),  a_j ~ π(·|s)
then Q̄ ← τ Q + (1 − τ) Q̄. The weights are normalised over the batch (no exponent clip) and
use the critics just updated; the target has no entropy term (the official rlkit code's α = 0).

Defaults are the official code's (rlkit ``awac_trainer.py`` and its MuJoCo script): λ = 2 (its
sweep; rlkit's default variant and d3rlpy use 1), one action sample for V, Adam 3e-4 for actor
and critics with an L2 penalty 1e-4 on the actor's weights (torch Adam's coupled
``weight_decay``), batch 1024, log σ = −6 + 6 sigmoid(p) (initially −3). d3rlpy 2.8.1 departs
in its target, which keeps SAC's entropy term with a fixed temperature of 1 (docs/algorithms.md).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import flax.struct
import jax
import jax.numpy as jnp
import optax
from flax.training.train_state import TrainState

from enoto.agents.base import (Batch, ConfigBase, Learner, all_finite, ensemble_diagnostics,
                                  gaussian_explore, gaussian_mean_action, keep_networks, soft_update)
from enoto.networks import EnsembleCritic, GaussianActor, gaussian_log_prob


@dataclasses.dataclass(frozen=True)
class AWACConfig(ConfigBase):
    """Hyperparameters of AWAC; defaults are the official code's (rlkit, MuJoCo)."""

    num_critics: int = 2
    """N, the number of Q-networks (their minimum gives the target, A and V)."""
    hidden_dims: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the critics (and of the actor unless ``actor_hidden_dims``)."""
    actor_hidden_dims: tuple[int, ...] | None = None
    """Hidden layer widths of the actor; None means ``hidden_dims`` (the official code: 4 × 256)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the critics."""
    actor_weight_decay: float = 1e-4
    """L2 penalty on the actor's parameters added to its gradient (torch Adam's weight_decay)."""
    batch_size: int = 1024
    """Transitions per gradient step (the paper's table and the official code: 1024)."""
    awac_lambda: float = 2.0
    """λ of the weights softmax_b(A / λ) (official MuJoCo sweep 2; rlkit default and d3rlpy 1)."""
    num_value_samples: int = 1
    """Actions drawn from π(·|s) for V(s)."""
    log_std_min: float = -6.0
    """Lower bound of the actor's log σ."""
    log_std_max: float = 0.0
    """Upper bound of the actor's log σ."""
    log_std_parameterization: Literal["clip", "sigmoid"] = "sigmoid"
    """sigmoid (official code and d3rlpy: log σ = min + sigmoid(p) (max − min)) or clip."""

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
    actor = GaussianActor(action_dim, config.actor_hidden_dims or config.hidden_dims, config.log_std_min,
                          config.log_std_max, config.log_std_parameterization, config.dtype)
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


# ---------------------------------------------------------------------------------------------
# Losses: module-level pure functions with explicit arguments.


def awac_weights(advantage: jax.Array, awac_lambda: float) -> jax.Array:
    """softmax_b(A / λ), stop-gradient: (B,) -> (B,), summing to 1."""
    return jax.lax.stop_gradient(jax.nn.softmax(advantage / awac_lambda))


def awac_actor_loss(log_prob: jax.Array, weights: jax.Array) -> jax.Array:
    """−Σ_b w_b log π(a_b|s_b): (B,), (B,) -> ()."""
    return -jnp.sum(weights * log_prob)


def critic_loss(q_pred: jax.Array, target: jax.Array) -> jax.Array:
    """Σ_i mean_b (Q_i(s, a) − y)²: q_pred (N, B), target (B,) -> ()."""
    return jnp.sum(jnp.mean((q_pred - target[None]) ** 2, axis=1))


# ---------------------------------------------------------------------------------------------
# The update.


def update(state: AWACState, batch: Batch, key: jax.Array, config: AWACConfig) -> tuple[AWACState, dict]:
    """One critic step, then one actor step against the updated critics, then the target update."""
    k_next, k_value = jax.random.split(key)
    obs, actions, next_obs = batch["observations"], batch["actions"], batch["next_observations"]
    next_mean, next_log_std = state.actor.apply_fn(state.actor.params, next_obs)
    next_actions = next_mean + jnp.exp(next_log_std) * jax.random.normal(k_next, next_mean.shape)  # unclipped, as rlkit
    q_next = jnp.min(state.critic.apply_fn(state.target_critic_params, next_obs, next_actions), axis=0)  # (B,)
    y = jax.lax.stop_gradient(batch["rewards"] + config.discount * (1.0 - batch["terminals"]) * q_next)

    def critic_loss_fn(params):
        q = state.critic.apply_fn(params, obs, actions)  # (N, B)
        return critic_loss(q, y), q

    (q_loss, q_pred), q_grads = jax.value_and_grad(critic_loss_fn, has_aux=True)(state.critic.params)
    critic = state.critic.apply_gradients(grads=q_grads)

    # Advantage with the updated critics; V from num_value_samples actions of π(·|s).
    mean, log_std = state.actor.apply_fn(state.actor.params, obs)
    k = config.num_value_samples
    eps = jax.random.normal(k_value, (k, *mean.shape))
    sampled = mean[None] + jnp.exp(log_std)[None] * eps  # (k, B, act)
    obs_k = jnp.broadcast_to(obs, (k, *obs.shape)).reshape(-1, obs.shape[-1])
    q_sampled = critic.apply_fn(critic.params, obs_k, sampled.reshape(-1, sampled.shape[-1]))  # (N, k B)
    value = jnp.mean(jnp.min(q_sampled, axis=0).reshape(k, -1), axis=0)  # (B,)
    advantage = jnp.min(critic.apply_fn(critic.params, obs, actions), axis=0) - value  # (B,)
    weights = awac_weights(advantage, config.awac_lambda)

    def actor_loss_fn(params):
        m, ls = state.actor.apply_fn(params, obs)
        return awac_actor_loss(gaussian_log_prob(actions, m, ls), weights)

    a_loss, a_grads = jax.value_and_grad(actor_loss_fn)(state.actor.params)
    actor = state.actor.apply_gradients(grads=a_grads)

    new_state = state.replace(actor=actor, critic=critic, step=state.step + 1,
                              target_critic_params=soft_update(critic.params, state.target_critic_params, config.tau))
    info = {
        "critic_loss": q_loss, "actor_loss": a_loss, "q_pred": jnp.mean(q_pred), "target_q": jnp.mean(y),
        "value": jnp.mean(value), "advantage": jnp.mean(advantage), "awac_weight_max": jnp.max(weights),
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
    ``optimizers`` restores or resets the Adam states."""
    return keep_networks(create_agent, state, online, optimizers)


LEARNER = Learner(
    name="awac", config_type=AWACConfig, state_type=AWACState, create=create_agent, update=update,
    eval_action=gaussian_mean_action, explore=gaussian_explore, diagnostics=diagnostics, switch=switch_to_online,
)
