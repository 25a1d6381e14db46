"""Balanced Replay with a pessimistic Q-ensemble (Lee et al., CoRL 2021; official code
shlee94/Off2OnRL), the paper's BR baseline (docs/algorithms.md, "BR").

An ensemble of A agents (A = 5), each a SAC agent with two critics, its own targets and its own
actor, all stacked along a leading agent axis (every member's computation is one vmapped call).

Offline: each agent is CQL (``enoto.agents.sacn``'s update with β > 0, vmapped over the agents,
on the same batches; each has its own initialisation and random draws). The official code has
no offline part (it loads five CQL agents trained by separate runs); this one is built from the
paper.

Online (``conservative_weight`` = 0), one update:
    ensemble policy  π_E(·|s) = tanh N(μ, σ²),  μ = mean_a μ_a(s),  σ² = mean_a (σ_a² + μ_a²) − μ²
    critics          y_a = r + γ (1 − d) [min_k Q̄_{a,k}(s', a') − α log π_E(a'|s')],  a' ~ π_E(·|s')
                     L_Q = Σ_a Σ_k mean_b (Q_{a,k}(s, a) − y_a)²
    actor            L_π = mean_b [α log π_E(ã|s) − mean_a min_k Q_{a,k}(s, ã)],  ã ~ π_E(·|s)
    temperature      one α shared by the agents, α · mean_b[−log π_E(ã|s) − H̄]
    density ratio    w(s, a) = relu(f(s, a)),  L_w = mean_off[−log(2 / (w + 1))] − mean_on[log(2w / (w + 1))]
    priorities       p_b = w(s_b, a_b)^{1/T} / mean_off w^{1/T}, clipped to [10⁻³, 10³]
with every loss taken from the state before the step (the official code's single forward pass).
The replay (``enoto.replay.balanced``, this learner's ``make_replay``) draws the RL batch from offline and online
transitions in proportion to p; the density ratio learns from uniform offline and online
batches.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, cast

import flax.linen as nn
import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.training.train_state import TrainState

from enoto.agents import sacn
from enoto.agents.base import (
    Batch,
    ConfigBase,
    Learner,
    all_finite,
    ensemble_diagnostics,
    key_from,
    soft_update,
    stack,
    unstack,
)
from enoto.ensemble.networks import (
    LOG_STD_MAX,
    LOG_STD_MIN,
    Temperature,
    deterministic_action,
    tanh_gaussian_sample,
    torch_default_init,
)
from enoto.replay import buffer as replays
from enoto.replay.balanced import balanced_replay


@dataclasses.dataclass(frozen=True)
class BRConfig(ConfigBase):
    """Hyperparameters of BR; defaults are the official code's (lr 3e-4 everywhere, batch 256,
    A = 5, T = 5) and, offline, enoto's CQL (β = 5, the deterministic backup)."""

    num_agents: int = 5
    """A, the agents of the ensemble."""
    num_critics: int = 2
    """Critics per agent (clipped double Q)."""
    hidden_dims: tuple[int, ...] = (256, 256)
    """Hidden layer widths of every actor, critic and of the density-ratio network."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actors."""
    critic_lr: float = 3e-4
    """Adam learning rate of the critics."""
    temperature_lr: float = 3e-4
    """Adam learning rate of log α."""
    ratio_lr: float = 3e-4
    """Adam learning rate of the density-ratio network."""
    batch_size: int = 256
    """Transitions per gradient step (and per side of the density ratio's batch)."""
    initial_temperature: float = 1.0
    """α at initialisation (and again at the switch: the official code does not load α)."""
    target_entropy: float | None = None
    """H̄; None means −|A|."""
    conservative_weight: float = 0.0
    """CQL's β of each agent offline; 0 online (SAC)."""
    cql_num_samples: int = 10
    """n, the action samples per kind of CQL's logsumexp (offline)."""
    backup: str = "deterministic"
    """Each agent's offline backup (``enoto.agents.sacn``); online the target is SAC's."""
    priority_temperature: float = 5.0
    """T of the priorities w^{1/T} (the official code's 5)."""
    init_online_fraction: float = 0.5
    """Share of the sampling mass the first 1,000 online transitions start with (the official
    code's default 0.5; its README runs 0.75)."""
    temperature_loss_form: Literal["log_alpha", "alpha"] = "log_alpha"
    """Online α loss: "log_alpha" is the official code's −log α · mean(log π + H̄)
    (``sacn.temperature_objective``); "alpha" is α · mean(−log π − H̄),
    whose gradient on log α is α times the official one."""
    temperature_order: Literal["first", "last"] = "first"
    """Offline, each agent's CQL update steps α before the critics and the actor use it ("first",
    enoto's CQL as the reference code) or after ("last"). Online the update reads every network
    before its step (the official code's single forward pass)."""
    switch_target: Literal["critic", "keep"] = "critic"
    """At the switch, each agent's target critics: "critic" sets them to copies of its critics (the
    official code's loading), "keep" keeps the offline targets."""

    def validate(self) -> None:
        self.validate_common()
        if self.num_agents < 1 or self.num_critics < 1:
            raise ValueError(
                f"num_agents and num_critics must be at least 1, got {self.num_agents}, {self.num_critics}"
            )
        if self.priority_temperature <= 0 or not 0 < self.init_online_fraction < 1:
            raise ValueError("priority_temperature must be positive and init_online_fraction in (0, 1)")
        if self.temperature_loss_form not in ("log_alpha", "alpha") or self.switch_target not in ("critic", "keep"):
            raise ValueError(
                f"temperature_loss_form {self.temperature_loss_form!r} (log_alpha, alpha) or switch_target "
                f"{self.switch_target!r} (critic, keep) unknown"
            )
        agent_config(self).validate()


def agent_config(config: BRConfig) -> sacn.SACNConfig:
    """One agent's SAC / CQL config."""
    return sacn.SACNConfig(
        num_critics=config.num_critics,
        hidden_dims=config.hidden_dims,
        actor_lr=config.actor_lr,
        critic_lr=config.critic_lr,
        temperature_lr=config.temperature_lr,
        discount=config.discount,
        tau=config.tau,
        batch_size=config.batch_size,
        initial_temperature=config.initial_temperature,
        target_entropy=config.target_entropy,
        target_rule="min",
        conservative_weight=config.conservative_weight,
        cql_num_samples=config.cql_num_samples,
        backup=cast(Any, config.backup) if config.conservative_weight > 0 else "soft",  # a str: SACN checks it
        compute_dtype=config.compute_dtype,
        temperature_order=config.temperature_order,
    )


class DensityRatio(nn.Module):
    """w(s, a) = relu(f(s, a)) ≥ 0, the last layer's bias starting at 1 (so w ≈ 1 at first)."""

    hidden_dims: tuple[int, ...]

    @nn.compact
    def __call__(self, observations: jax.Array, actions: jax.Array) -> jax.Array:
        x = jnp.concatenate([observations, actions], axis=-1)
        for width in self.hidden_dims:
            x = nn.relu(nn.Dense(width, kernel_init=torch_default_init())(x))
        return nn.relu(nn.Dense(1, kernel_init=torch_default_init(), bias_init=nn.initializers.ones)(x)[..., 0])  # (B,)


class BRState(flax.struct.PyTreeNode):
    """The agents (``sacn`` states stacked along axis A), the shared temperature and the density ratio."""

    agents: sacn.AgentState
    temperature: TrainState
    ratio: TrainState
    step: jax.Array
    observation_dim: int = flax.struct.field(pytree_node=False, default=0)
    action_dim: int = flax.struct.field(pytree_node=False, default=0)


def create_agent(key: jax.Array, observation_dim: int, action_dim: int, config: BRConfig) -> BRState:
    """A fresh agents (each its own key), α, and the density ratio."""
    config.validate()
    k_agents, k_temp, k_ratio = jax.random.split(key, 3)
    agents = stack(
        [
            sacn.create_agent(k, observation_dim, action_dim, agent_config(config))
            for k in jax.random.split(k_agents, config.num_agents)
        ]
    )
    temperature = Temperature(config.initial_temperature)
    ratio = DensityRatio(config.hidden_dims)
    obs, act = jnp.zeros((1, observation_dim)), jnp.zeros((1, action_dim))
    return BRState(
        agents=agents,
        temperature=TrainState.create(
            apply_fn=temperature.apply, params=temperature.init(k_temp), tx=optax.adam(config.temperature_lr)
        ),
        ratio=TrainState.create(
            apply_fn=ratio.apply, params=ratio.init(k_ratio, obs, act), tx=optax.adam(config.ratio_lr)
        ),
        step=jnp.zeros((), jnp.int32),
        observation_dim=observation_dim,
        action_dim=action_dim,
    )


# ---------------------------------------------------------------------------------------------
# Losses: module-level pure functions with explicit arguments.


def ensemble_gaussian(means: jax.Array, log_stds: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The agents' pre-tanh Gaussians as one: μ = mean_a μ_a, σ² = mean_a (σ_a² + μ_a²) − μ²,
    log σ clipped as each actor's. (A, ..., act) -> (..., act), (..., act)."""
    mean = jnp.mean(means, axis=0)
    var = jnp.mean(jnp.exp(2.0 * log_stds) + means**2, axis=0) - mean**2
    return mean, jnp.clip(0.5 * jnp.log(jnp.maximum(var, 1e-12)), LOG_STD_MIN, LOG_STD_MAX)


def ratio_loss(w_offline: jax.Array, w_online: jax.Array) -> jax.Array:
    """The Jensen-Shannon form whose minimiser is w = d_online / d_offline (both (B,) -> ())."""
    return jnp.mean(-jnp.log(2.0 / (w_offline + 1.0) + 1e-10)) - jnp.mean(
        jnp.log(2.0 * w_online / (w_online + 1.0) + 1e-10)
    )


def priorities(w_batch: jax.Array, w_offline: jax.Array, temperature: float) -> jax.Array:
    """w^{1/T} normalised by its mean over offline samples, clipped to [10⁻³, 10³]: (B,), (B',) -> (B,)."""
    scaled = w_batch ** (1.0 / temperature)
    return jnp.clip(scaled / (jnp.mean(w_offline ** (1.0 / temperature)) + 1e-10), 1e-3, 1e3)


def critic_loss(q: jax.Array, y: jax.Array) -> jax.Array:
    """Σ_a Σ_k mean_b (Q_{a,k} − y_a)²: q (A, K, B), y (A, B) -> ()."""
    return jnp.sum(jnp.mean((q - y[:, None, :]) ** 2, axis=-1))


# ---------------------------------------------------------------------------------------------
# The update.


def _policy(agents: sacn.AgentState, actor_params: Any, observations: jax.Array):
    """π_E's pre-tanh (μ, log σ) from the agents' actors: (B, obs) -> (B, act) each."""
    means, log_stds = jax.vmap(lambda p: agents.actor.apply_fn(p, observations))(actor_params)  # (A, B, act)
    return ensemble_gaussian(means, log_stds)


def _q(agents: sacn.AgentState, critic_params: Any, observations: jax.Array, actions: jax.Array) -> jax.Array:
    """Every agent's critics: (B, obs), (B, act) -> (A, K, B)."""
    return jax.vmap(lambda p: agents.critic.apply_fn(p, observations, actions))(critic_params)


def _step(train_states: TrainState, grads: Any) -> TrainState:
    """Each agent's Adam step (its own moments and count)."""
    return jax.vmap(lambda s, g: s.apply_gradients(grads=g))(train_states, grads)


def _ratio_step(ratio: TrainState, batch: Batch, config: BRConfig) -> tuple[TrainState, jax.Array, jax.Array]:
    """The density ratio's step on its offline and online samples, and the batch's new
    priorities (B,) from the ratio before that step."""
    w = lambda p, o, a: ratio.apply_fn(p, o, a)  # noqa: E731
    off_obs, off_act = batch["ratio_offline_observations"], batch["ratio_offline_actions"]
    on_obs, on_act = batch["ratio_online_observations"], batch["ratio_online_actions"]
    w_loss, w_grads = jax.value_and_grad(lambda p: ratio_loss(w(p, off_obs, off_act), w(p, on_obs, on_act)))(
        ratio.params
    )
    new_priorities = jax.lax.stop_gradient(
        priorities(
            w(ratio.params, batch["observations"], batch["actions"]),
            w(ratio.params, off_obs, off_act),
            config.priority_temperature,
        )
    )
    return ratio.apply_gradients(grads=w_grads), w_loss, new_priorities


def bellman_target(
    agents: sacn.AgentState, batch: Batch, key: jax.Array, alpha: jax.Array, discount: float
) -> jax.Array:
    """Online, each agent's soft backup from the ensemble policy π_E: y_a = r + γ (1 − d)
    (min_k Q̄_{a,k}(s', a') − α log π_E(a'|s')), one a' ~ π_E(·|s') shared by the agents, Q̄ the
    agents' target critics. -> (A, B), without gradient."""
    next_obs = batch["next_observations"]
    next_actions, next_logp = tanh_gaussian_sample(key, *_policy(agents, agents.actor.params, next_obs))
    q_next = jnp.min(_q(agents, agents.target_critic_params, next_obs, next_actions), axis=1)  # (A, B)
    return jax.lax.stop_gradient(
        batch["rewards"] + discount * (1.0 - batch["terminals"]) * (q_next - alpha * next_logp)
    )


def update(state: BRState, batch: Batch, key: jax.Array, config: BRConfig) -> tuple[BRState, dict]:
    """Offline: each agent's CQL update. Online: the ensemble's SAC update, the density ratio's
    step and the batch's new priorities (``info["priorities"]``, (B,))."""
    if config.conservative_weight > 0:
        keys = jax.random.split(key, config.num_agents)
        agents, infos = jax.vmap(lambda s, k: sacn.update(s, batch, k, agent_config(config)))(state.agents, keys)
        info = {k: jnp.mean(v) for k, v in infos.items() if k != "finite"}
        return state.replace(agents=agents, step=state.step + 1), {**info, "finite": jnp.all(infos["finite"])}
    agents = state.agents
    k_next, k_pi = jax.random.split(key)
    obs, actions = batch["observations"], batch["actions"]
    alpha = state.temperature.apply_fn(state.temperature.params)
    target_entropy = -float(state.action_dim) if config.target_entropy is None else config.target_entropy

    y = bellman_target(agents, batch, k_next, alpha, config.discount)  # (A, B)
    (c_loss, q_pred), c_grads = jax.value_and_grad(
        lambda p: (lambda q: (critic_loss(q, y), q))(_q(agents, p, obs, actions)), has_aux=True
    )(agents.critic.params)

    def actor_loss_fn(params):
        sampled, logp = tanh_gaussian_sample(k_pi, *_policy(agents, params, obs))
        q = jnp.mean(jnp.min(_q(agents, agents.critic.params, obs, sampled), axis=1), axis=0)  # (B,)
        return jnp.mean(alpha * logp - q), logp

    (a_loss, logp), a_grads = jax.value_and_grad(actor_loss_fn, has_aux=True)(agents.actor.params)
    t_loss, t_grads = jax.value_and_grad(
        lambda p: sacn.temperature_objective(
            state.temperature.apply_fn, p, logp, target_entropy, config.temperature_loss_form
        )
    )(state.temperature.params)

    ratio, w_loss, new_priorities = _ratio_step(state.ratio, batch, config)

    critic = _step(agents.critic, c_grads)
    actor = _step(agents.actor, a_grads)
    agents = agents.replace(
        critic=critic,
        actor=actor,
        step=agents.step + 1,
        target_critic_params=soft_update(critic.params, agents.target_critic_params, config.tau),
    )
    temperature = state.temperature.apply_gradients(grads=t_grads)
    info = {
        "critic_loss": c_loss,
        "actor_loss": a_loss,
        "temperature_loss": t_loss,
        "temperature": alpha,
        "entropy": -jnp.mean(logp),
        "q_pred": jnp.mean(q_pred),
        "target_q": jnp.mean(y),
        "ratio_loss": w_loss,
        "priority": jnp.mean(new_priorities),
        "priorities": new_priorities,
        "finite": all_finite(c_loss, a_loss, t_loss, w_loss, critic.params, actor.params, ratio.params),
    }
    return state.replace(agents=agents, temperature=temperature, ratio=ratio, step=state.step + 1), info


# ---------------------------------------------------------------------------------------------
# Acting, diagnostics, the switch.


def eval_action(state: BRState, observation: jax.Array) -> jax.Array:
    """tanh of π_E's mean. (obs,) or (B, obs)."""
    return deterministic_action(_policy(state.agents, state.agents.actor.params, observation)[0])


def explore(state: BRState, observation: jax.Array, key: jax.Array, head: jax.Array, config: BRConfig) -> jax.Array:
    """a ~ π_E(·|s)."""
    del head, config
    return tanh_gaussian_sample(key, *_policy(state.agents, state.agents.actor.params, observation))[0]


def diagnostics(state: BRState, batch: Batch) -> dict:
    """Mean Q(s, a_data) and its std over all A·K critics, and ‖tanh μ_E(s) − a_data‖."""
    obs, actions = batch["observations"], batch["actions"]
    q = _q(state.agents, state.agents.critic.params, obs, actions)  # (A, K, B)
    return ensemble_diagnostics(q.reshape(-1, q.shape[-1]), eval_action(state, obs), actions)


def switch_to_online(state: BRState, online: BRConfig, optimizers: str = "reset") -> BRState:
    """Offline → online: every agent's actor, critics and targets carry over through sacn's
    switch (Adam states reset by default: the official code loads the networks only); the
    shared α starts afresh at ``initial_temperature`` and the density ratio afresh (its key
    drawn from the agents' parameters, so that seeds differ); with ``switch_target = "critic"``
    each agent's target critics start as copies of its critics (the official code's loading)."""
    agents = stack(
        [
            sacn.switch_to_online(unstack(state.agents, a), agent_config(online), optimizers)
            for a in range(online.num_agents)
        ]
    )
    if online.switch_target == "critic":
        agents = agents.replace(target_critic_params=agents.critic.params)
    fresh = create_agent(key_from(state.agents.actor.params), state.observation_dim, state.action_dim, online)
    return fresh.replace(agents=agents, step=state.step if optimizers == "restore" else fresh.step)


def make_replay(
    config: BRConfig,
    run: replays.BufferSettings,
    observation_dim: int,
    action_dim: int,
    arrays: dict | None,
    rng: np.random.Generator,
    saved: dict | None = None,
) -> replays.Replay:
    """Online (β = 0), Balanced Replay over the dataset and the online buffer, the first 1,000
    online transitions holding ``init_online_fraction`` of the mass; with CQL kept (β > 0) the
    uniform replay."""
    if config.conservative_weight > 0:
        return replays.uniform_replay(config, run, observation_dim, action_dim, arrays, rng, saved)
    return balanced_replay(run, observation_dim, action_dim, arrays, rng, config.init_online_fraction, saved)


LEARNER = Learner(
    name="br",
    config_type=BRConfig,
    state_type=BRState,
    create=create_agent,
    update=update,
    eval_action=eval_action,
    explore=explore,
    diagnostics=diagnostics,
    switch=switch_to_online,
    make_replay=make_replay,
)
