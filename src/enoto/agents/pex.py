"""PEX: policy expansion (Zhang et al., ICLR 2023; official code Haichao-Zhang/PEX), the
paper's PEX baseline (docs/algorithms.md, "PEX").

Offline the learner is IQL (``enoto.agents.iql``'s update, unchanged). At the switch the
pre-trained policy π_β is frozen and a new policy π_θ, freshly initialised, joins it; the
critics, target critics and V carry over. Online, with Q_min = min_i Q_i and β' the inverse
temperature:
    acting:     a_1 = mean of π_β(s), a_2 ~ π_θ(·|s) unclipped,  k ~ Categorical(softmax(β' Q_min(s, a_k)))
    V, Q:       IQL's expectile and TD losses, y = r̃ + γ (1 − d) V(s') with V before its step
    target:     Q̄ ← τ Q + (1 − τ) Q̄
    π_θ:        L = −mean_b min(exp(β (min_i Q̄_i(s, a_c) − V(s))), w_max) · log π_θ(a_c|s),
                a_c the composite policy's action drawn on the batch's states
in that order (the official code's). π_θ's sample a_2 is an unsquashed Normal draw, never
clipped (``pex/algorithms/pex.py``): it is scored by the critics, sent to the environment (which
clamps the controls), stored in the buffer and fitted by the AWR loss as drawn;
``clip_sample = True`` clips it to [−1, 1] everywhere. Evaluation acts with the composite
policy's greedy choice over the two deterministic actions (argmax_k Q_min(s, a_k) with a_2 =
mean of π_θ); the official code draws π_θ's sample and the choice ε-greedily with ε = 0.1.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, cast

import flax.struct
import jax
import jax.numpy as jnp
from flax.training.train_state import TrainState

from enoto.agents import iql
from enoto.agents.base import Batch, Learner, all_finite, ensemble_diagnostics, keep_networks, key_from, soft_update
from enoto.ensemble.networks import gaussian_log_prob


@dataclasses.dataclass(frozen=True)
class PEXConfig(iql.IQLConfig):
    """IQL's settings, and the expansion's. Defaults for the method are the official code's
    locomotion example (expectile 0.9, β = 10, β' = 10; the method sets them)."""

    expand: bool = False
    """Policy expansion: False trains one policy with IQL (the offline phase); True acts with
    the frozen pre-trained policy and the new one, and trains the new one (online)."""
    inv_temperature: float = 10.0
    """β' of the Boltzmann choice between the policies' actions (the official code's 10)."""
    switch_target: Literal["critic", "keep"] = "keep"
    """At the switch the target critics keep their pre-trained values (PEX's learner loads them,
    ``copy_to_target=False``); "critic" makes them copies of the critics (IQL's default)."""

    def validate(self) -> None:
        super().validate()
        if self.inv_temperature <= 0:
            raise ValueError(f"inv_temperature must be positive, got {self.inv_temperature}")


class PEXState(flax.struct.PyTreeNode):
    """IQL's networks, plus the frozen policy π_β (a copy of ``actor`` until the switch)."""

    actor: TrainState
    """Offline: the IQL policy. Online: the new policy π_θ."""
    critic: TrainState
    target_critic_params: Any
    value: TrainState
    frozen_actor_params: Any
    """π_β's parameters, never updated."""
    expanded: jax.Array
    """() bool: whether the switch has added π_θ (evaluation reads it)."""
    step: jax.Array
    observation_dim: int = flax.struct.field(pytree_node=False, default=0)
    action_dim: int = flax.struct.field(pytree_node=False, default=0)


def create_agent(key: jax.Array, observation_dim: int, action_dim: int, config: PEXConfig) -> PEXState:
    """IQL's fresh networks; π_β starts as a copy of the policy (it matters only after the switch)."""
    base = iql.create_agent(key, observation_dim, action_dim, config)
    return PEXState(
        actor=base.actor,
        critic=base.critic,
        target_critic_params=base.target_critic_params,
        value=base.value,
        frozen_actor_params=base.actor.params,
        expanded=jnp.asarray(False),
        step=base.step,
        observation_dim=observation_dim,
        action_dim=action_dim,
    )


# ---------------------------------------------------------------------------------------------
# The composite policy: pure functions of the networks.


def min_q(critic: TrainState, params: Any, observations: jax.Array, actions: jax.Array) -> jax.Array:
    """min_i Q_i(s, a) for any leading shape: (..., obs), (..., act) -> (...)."""
    lead = observations.shape[:-1]
    q = critic.apply_fn(
        params, observations.reshape(-1, observations.shape[-1]), actions.reshape(-1, actions.shape[-1])
    )
    return jnp.min(q, axis=0).reshape(lead)


def choose(q: jax.Array, inv_temperature: float, key: jax.Array | None) -> jax.Array:
    """Index of the chosen policy per state: a draw from softmax(β' q) over the last axis, or its
    argmax when ``key`` is None. q: (..., P) -> (...) int."""
    if key is None:
        return jnp.argmax(q, axis=-1)
    return jax.random.categorical(key, inv_temperature * q, axis=-1)


def composite_action(
    state: PEXState, observations: jax.Array, key: jax.Array | None, inv_temperature: float, clip: bool = False
) -> tuple[jax.Array, jax.Array]:
    """The expanded policy's action and choice (1 = the new policy). With a key: π_θ's action is
    a Gaussian sample (clipped to [−1, 1] only with ``clip``; the official code never clips) and
    the choice a Boltzmann draw; without: π_θ's mean and the argmax.
    observations (..., obs) -> (..., act), (...)."""
    proposal_frozen = state.actor.apply_fn(state.frozen_actor_params, observations)[0]  # (..., act)
    mean, log_std = state.actor.apply_fn(state.actor.params, observations)
    if key is None:
        proposal_new = mean
    else:
        key, k_sample = jax.random.split(key)
        proposal_new = iql.gaussian_sample(mean, log_std, k_sample, clip)
    q = jnp.stack(
        [
            min_q(state.critic, state.critic.params, observations, proposal_frozen),
            min_q(state.critic, state.critic.params, observations, proposal_new),
        ],
        axis=-1,
    )  # (..., 2)
    k = choose(q, inv_temperature, key)
    return jnp.where((k == 1)[..., None], proposal_new, proposal_frozen), k


# ---------------------------------------------------------------------------------------------
# The update.


def update(state: PEXState, batch: Batch, key: jax.Array, config: PEXConfig) -> tuple[PEXState, dict]:
    """Offline (``expand`` False): IQL's update. Online: V, Q, the target update, then π_θ on
    the composite policy's actions (the official code's order)."""
    if not config.expand:  # PEXState holds IQLState's fields, all IQL's update reads and replaces
        return cast("tuple[PEXState, dict]", iql.update(cast(iql.IQLState, state), batch, key, config))
    obs, actions, next_obs = batch["observations"], batch["actions"], batch["next_observations"]
    rewards = config.reward_scale * batch["rewards"] + config.reward_shift
    q_target = iql.target_q(state, obs, actions)  # (B,)
    next_v = state.value.apply_fn(state.value.params, next_obs)  # (B,), V before its step

    def value_loss_fn(params):
        v = state.value.apply_fn(params, obs)
        return iql.expectile_loss(q_target - v, config.expectile), v

    (v_loss, v), v_grads = jax.value_and_grad(value_loss_fn, has_aux=True)(state.value.params)
    value = state.value.apply_gradients(grads=v_grads)
    y = jax.lax.stop_gradient(rewards + config.discount * (1.0 - batch["terminals"]) * next_v)

    def critic_loss_fn(params):
        q = state.critic.apply_fn(params, obs, actions)  # (N, B)
        return iql.critic_loss(q, y), q

    (q_loss, q_pred), q_grads = jax.value_and_grad(critic_loss_fn, has_aux=True)(state.critic.params)
    critic = state.critic.apply_gradients(grads=q_grads)
    target_params = soft_update(critic.params, state.target_critic_params, config.tau)
    moved = state.replace(critic=critic, value=value, target_critic_params=target_params)
    chosen, k = jax.lax.stop_gradient(composite_action(moved, obs, key, config.inv_temperature, config.clip_sample))
    advantage = min_q(critic, target_params, obs, chosen) - value.apply_fn(value.params, obs)  # (B,)
    weights = iql.awr_weights(advantage, config.advantage_temperature, config.max_weight)

    def actor_loss_fn(params):
        mean, log_std = state.actor.apply_fn(params, obs)
        return iql.awr_actor_loss(gaussian_log_prob(chosen, mean, log_std), weights)

    a_loss, a_grads = jax.value_and_grad(actor_loss_fn)(state.actor.params)
    actor = state.actor.apply_gradients(grads=a_grads)
    info = {
        "critic_loss": q_loss,
        "value_loss": v_loss,
        "actor_loss": a_loss,
        "q_pred": jnp.mean(q_pred),
        "target_q": jnp.mean(y),
        "value": jnp.mean(v),
        "advantage": jnp.mean(advantage),
        "awr_weight": jnp.mean(weights),
        "new_policy_share": jnp.mean(k.astype(jnp.float32)),
        "finite": all_finite(q_loss, v_loss, a_loss, critic.params, actor.params, value.params),
    }
    return moved.replace(actor=actor, step=state.step + 1), info


# ---------------------------------------------------------------------------------------------
# Acting, diagnostics, the switch.


def eval_action(state: PEXState, observation: jax.Array) -> jax.Array:
    """Before the switch IQL's (the policy's mean); after it the composite policy's greedy choice
    between the two policies' means. (obs,) or (B, obs)."""
    plain = state.actor.apply_fn(state.actor.params, observation)[0]
    composite, _ = composite_action(state, observation, None, 1.0)  # the argmax ignores β'
    return jnp.where(state.expanded, composite, plain)


def explore(state: PEXState, observation: jax.Array, key: jax.Array, head: jax.Array, config: PEXConfig) -> jax.Array:
    """Online: the composite policy's Boltzmann draw; offline configs: IQL's Gaussian sample."""
    if not config.expand:
        return iql.explore(cast(iql.IQLState, state), observation, key, head, config)  # IQLState's fields
    return composite_action(state, observation, key, config.inv_temperature, config.clip_sample)[0]


def diagnostics(state: PEXState, batch: Batch) -> dict:
    """Mean Q(s, a_data), std over the critics, and ‖evaluation action − a_data‖ on dataset transitions."""
    obs, actions = batch["observations"], batch["actions"]
    q = state.critic.apply_fn(state.critic.params, obs, actions)  # (N, B)
    return ensemble_diagnostics(q, eval_action(state, obs), actions)


def switch_to_online(state: PEXState, online: PEXConfig, optimizers: str = "reset") -> PEXState:
    """Offline → online: critics, target critics and V carry over (their Adam states restored or
    reset by ``optimizers``; the method resets them, as the official code builds new optimisers);
    with ``expand`` the pre-trained policy becomes π_β, frozen, and π_θ starts fresh (its
    initialisation key drawn from π_β's parameters, so that seeds differ). The target critics are
    kept (PEX's learner loads them) unless ``switch_target = "critic"``."""
    kept = iql.reset_target(keep_networks(create_agent, state, online, optimizers), online)
    if not online.expand or bool(state.expanded):
        return kept
    fresh = iql.create_agent(key_from(state.actor.params), state.observation_dim, state.action_dim, online).actor
    return kept.replace(frozen_actor_params=state.actor.params, actor=fresh, expanded=jnp.asarray(True))


LEARNER = Learner(
    name="pex",
    config_type=PEXConfig,
    state_type=PEXState,
    create=create_agent,
    update=update,
    eval_action=eval_action,
    explore=explore,
    diagnostics=diagnostics,
    switch=switch_to_online,
    prepare=iql.prepare,
)
