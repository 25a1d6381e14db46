"""IQL: implicit Q-learning (Kostrikov et al., ICLR 2022), offline and for online fine-tuning
with the same losses (docs/algorithms.md, "IQL"). The paper's IQL baseline, from PEX's official
code (Haichao-Zhang/PEX, ``pex/algorithms/iql.py`` and ``iql_online.py``), as the paper's appendix
names it.

With Q̄ the target critics, V the value network, V⁻ the value network before this update's step
and π a Gaussian around tanh(m(s)):
    value (expectile τ):  L_V = mean_b |τ − 1(u < 0)| u²,  u = min_i Q̄_i(s, a) − V(s)
    actor (AWR, β):       L_π = −mean_b min(exp(β (min_i Q̄_i(s, a) − V⁻(s))), w_max) · log π(a|s)
    critics:              L_Q = Σ_i mean_b (Q_i(s, a) − y)²,  y = r̃ + γ (1 − d) V⁻(s')
with r̃ = reward_scale · r + reward_shift, then Q̄ ← τ Q + (1 − τ) Q̄. PEX's code reads V before
its step in both the advantage and the target (it computes them before stepping V), so the
order of the three steps changes nothing; ``advantage_value`` and ``critic_target_value``
= "updated" read the V just stepped instead (ikostrikov/implicit_q_learning's order: V, π, Q).
PEX's critic loss is the mean over the two critics, enoto's the sum: Adam makes them the same
step but for its ε (docs/algorithms.md).

Field defaults follow PEX's code (its update rules, lr 3e-4, two critics, π's sample unclipped,
the target critics reset to the critics at the switch); τ = 0.7 and β = 3 are ikostrikov's
locomotion values, and the method ``iql`` sets PEX's (``enoto.run.methods.IQL``). The actor's
learning rate decays by a cosine over the offline steps when the method sets
``actor_lr_decay_steps`` (PEX's offline script) and is constant online (its online script builds
new optimisers with no schedule). Rewards: as they are by default (PEX's locomotion rule);
``reward_normalization="return_range"`` scales them by 1000 / (max − min episode return of the
dataset), ikostrikov's locomotion rule, resolved from the dataset by :func:`prepare` and applied
to offline and online rewards alike.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, TypeVar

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
    gaussian_mean_action,
    keep_networks,
    soft_update,
)
from enoto.ensemble.networks import EnsembleCritic, GaussianActor, ValueNetwork, gaussian_log_prob


@dataclasses.dataclass(frozen=True)
class IQLConfig(ConfigBase):
    """Hyperparameters of IQL; defaults are PEX's code's, but τ and β (ikostrikov's locomotion)."""

    num_critics: int = 2
    """N, the number of Q-networks (their minimum enters the value and actor losses)."""
    hidden_dims: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor, the critics and the value network."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor (its peak when ``actor_lr_decay_steps`` > 0)."""
    critic_lr: float = 3e-4
    """Adam learning rate of the critics."""
    value_lr: float = 3e-4
    """Adam learning rate of the value network."""
    actor_lr_decay_steps: int = 0
    """Cosine decay of the actor's learning rate to 0 over this many updates (PEX's offline
    script decays over all offline steps); 0 keeps it constant (its online script)."""
    batch_size: int = 256
    """Transitions per gradient step."""
    expectile: float = 0.7
    """τ of the expectile value loss (ikostrikov: 0.7 locomotion, 0.9 AntMaze; PEX's examples 0.9)."""
    advantage_temperature: float = 3.0
    """β of the advantage weight exp(β A) (ikostrikov: 3 locomotion, 10 AntMaze; PEX's code 10)."""
    max_weight: float = 100.0
    """Upper clip of the advantage weight."""
    critic_target_value: Literal["updated", "before_step"] = "before_step"
    """Which V the critics' target y = r + γ (1 − d) V(s') reads: the one before this update's
    step (PEX's code, and d3rlpy, which steps Q and V together) or the one just stepped
    (ikostrikov's order). PEX's online update always reads V before its step."""
    advantage_value: Literal["updated", "before_step"] = "before_step"
    """Which V the actor's advantage min_i Q̄_i(s, a) − V(s) reads: the one before this update's
    step (PEX's code) or the one just stepped (ikostrikov's order). IQL's update only: PEX's
    online π_θ reads the stepped V, as its code does."""
    clip_sample: bool = False
    """Clip π's exploring sample (PEX: π_θ's, in acting and in its update's composite action) to
    [−1, 1]. PEX's code leaves it unclipped: the environment clamps the controls, the buffer
    stores the sample as drawn. ikostrikov's code clips."""
    switch_target: Literal["critic", "keep"] = "critic"
    """At the switch, the target critics become copies of the critics (PEX's ``IQL_online``,
    ``copy_to_target=True``) or keep their pre-trained values (PEX's own learner, ikostrikov's
    single process)."""
    log_std_min: float = -5.0
    """Lower bound of the actor's log σ."""
    log_std_max: float = 2.0
    """Upper bound of the actor's log σ."""
    log_std_parameterization: Literal["clip", "sigmoid"] = "clip"
    """clip (official code: a free parameter clipped to the bounds, σ = 1 at start) or sigmoid
    (d3rlpy: the bounds' sigmoid mix, log σ = −1.5 at start)."""
    reward_normalization: Literal["none", "return_range"] = "none"
    """none: rewards as they are (PEX's code); return_range: multiply them by 1000 / (max − min
    episode return of the dataset) (ikostrikov's locomotion rule)."""
    reward_scale: float = 1.0
    """Multiplies every reward in the losses (set by :func:`prepare` for return_range)."""
    reward_shift: float = 0.0
    """Added to every scaled reward (−1 on AntMaze in the official code)."""

    def validate(self) -> None:
        """Raise ValueError naming the field when a setting cannot work."""
        self.validate_common()
        if not 0 < self.expectile < 1:
            raise ValueError(f"expectile must be in (0, 1), got {self.expectile}")
        if self.actor_lr_decay_steps < 0:
            raise ValueError(f"actor_lr_decay_steps must be >= 0, got {self.actor_lr_decay_steps}")


class IQLState(flax.struct.PyTreeNode):
    """Everything an IQL update changes."""

    actor: TrainState
    critic: TrainState
    target_critic_params: Any
    value: TrainState
    step: jax.Array
    observation_dim: int = flax.struct.field(pytree_node=False, default=0)
    action_dim: int = flax.struct.field(pytree_node=False, default=0)


def _actor_optimizer(config: IQLConfig) -> optax.GradientTransformation:
    """Adam with a cosine or constant schedule; both have the same state, so a switch between
    them can carry the optimiser state."""
    if config.actor_lr_decay_steps > 0:
        schedule = optax.cosine_decay_schedule(config.actor_lr, config.actor_lr_decay_steps)
    else:
        schedule = optax.constant_schedule(config.actor_lr)
    return optax.chain(optax.scale_by_adam(), optax.scale_by_learning_rate(schedule))


def create_agent(key: jax.Array, observation_dim: int, action_dim: int, config: IQLConfig) -> IQLState:
    """Fresh networks and optimisers; target critics start equal to the critics."""
    config.validate()
    actor = GaussianActor(
        action_dim,
        config.hidden_dims,
        config.log_std_min,
        config.log_std_max,
        config.log_std_parameterization,
        config.dtype,
    )
    critic = EnsembleCritic(config.num_critics, config.hidden_dims, config.dtype)
    value = ValueNetwork(config.hidden_dims, config.dtype)
    k_actor, k_critic, k_value = jax.random.split(key, 3)
    obs = jnp.zeros((1, observation_dim), jnp.float32)
    act = jnp.zeros((1, action_dim), jnp.float32)
    critic_params = critic.init(k_critic, obs, act)
    return IQLState(
        actor=TrainState.create(apply_fn=actor.apply, params=actor.init(k_actor, obs), tx=_actor_optimizer(config)),
        critic=TrainState.create(apply_fn=critic.apply, params=critic_params, tx=optax.adam(config.critic_lr)),
        target_critic_params=critic_params,
        value=TrainState.create(apply_fn=value.apply, params=value.init(k_value, obs), tx=optax.adam(config.value_lr)),
        step=jnp.zeros((), jnp.int32),
        observation_dim=observation_dim,
        action_dim=action_dim,
    )


IQLConfigT = TypeVar("IQLConfigT", bound=IQLConfig)
"""IQL's config or one extending it (PEX's): :func:`prepare` returns the type it is given."""


def prepare(config: IQLConfigT, dataset: Any) -> IQLConfigT:
    """Resolve ``reward_normalization`` from the dataset into ``reward_scale``."""
    if config.reward_normalization == "none":
        return config
    if dataset is None:
        raise ValueError("reward_normalization='return_range' needs the offline dataset")
    spread = float(dataset.episode_returns.max() - dataset.episode_returns.min())
    if spread <= 0:
        raise ValueError("reward_normalization='return_range': the dataset's episode returns are all equal")
    return dataclasses.replace(config, reward_scale=1000.0 / spread)


# ---------------------------------------------------------------------------------------------
# Losses: module-level pure functions with explicit arguments.


def expectile_loss(diff: jax.Array, expectile: float) -> jax.Array:
    """mean_b |τ − 1(u < 0)| u², u = diff: (B,) -> ()."""
    weight = jnp.where(diff > 0, expectile, 1.0 - expectile)
    return jnp.mean(weight * diff**2)


def awr_weights(advantage: jax.Array, temperature: float, max_weight: float) -> jax.Array:
    """min(exp(β A), w_max), stop-gradient: (B,) -> (B,)."""
    return jax.lax.stop_gradient(jnp.minimum(jnp.exp(temperature * advantage), max_weight))


def awr_actor_loss(log_prob: jax.Array, weights: jax.Array) -> jax.Array:
    """−mean_b w log π(a|s): (B,), (B,) -> ()."""
    return -jnp.mean(weights * log_prob)


def critic_loss(q_pred: jax.Array, target: jax.Array) -> jax.Array:
    """Σ_i mean_b (Q_i(s, a) − y)²: q_pred (N, B), target (B,) -> ()."""
    return jnp.sum(jnp.mean((q_pred - target[None]) ** 2, axis=1))


# ---------------------------------------------------------------------------------------------
# The update.


def target_q(state: Any, observations: jax.Array, actions: jax.Array) -> jax.Array:
    """min_i Q̄_i(s, a) from the target critics Q̄: V's expectile target and the advantage's Q
    (PEX's learner reads it too). (B, obs), (B, act) -> (B,)."""
    return jnp.min(state.critic.apply_fn(state.target_critic_params, observations, actions), axis=0)


def update(state: IQLState, batch: Batch, key: jax.Array, config: IQLConfig) -> tuple[IQLState, dict]:
    """One step of V, π and Q, then the target update. π's advantage and Q's target read V
    before its step or after it (``advantage_value``, ``critic_target_value``; PEX's code:
    before, for both)."""
    del key  # IQL's update draws no random numbers
    obs, actions, next_obs = batch["observations"], batch["actions"], batch["next_observations"]
    rewards = config.reward_scale * batch["rewards"] + config.reward_shift
    q_target = target_q(state, obs, actions)  # (B,)

    def value_loss_fn(params):
        v = state.value.apply_fn(params, obs)  # (B,)
        return expectile_loss(q_target - v, config.expectile), v

    (v_loss, v), v_grads = jax.value_and_grad(value_loss_fn, has_aux=True)(state.value.params)
    value = state.value.apply_gradients(grads=v_grads)

    v_advantage = v if config.advantage_value == "before_step" else value.apply_fn(value.params, obs)
    advantage = q_target - v_advantage  # (B,)
    weights = awr_weights(advantage, config.advantage_temperature, config.max_weight)

    def actor_loss_fn(params):
        mean, log_std = state.actor.apply_fn(params, obs)
        return awr_actor_loss(gaussian_log_prob(actions, mean, log_std), weights)

    a_loss, a_grads = jax.value_and_grad(actor_loss_fn)(state.actor.params)
    actor = state.actor.apply_gradients(grads=a_grads)

    v_params = value.params if config.critic_target_value == "updated" else state.value.params
    y = jax.lax.stop_gradient(
        rewards + config.discount * (1.0 - batch["terminals"]) * value.apply_fn(v_params, next_obs)
    )

    def critic_loss_fn(params):
        q = state.critic.apply_fn(params, obs, actions)  # (N, B)
        return critic_loss(q, y), q

    (q_loss, q_pred), q_grads = jax.value_and_grad(critic_loss_fn, has_aux=True)(state.critic.params)
    critic = state.critic.apply_gradients(grads=q_grads)

    new_state = state.replace(
        actor=actor,
        critic=critic,
        value=value,
        step=state.step + 1,
        target_critic_params=soft_update(critic.params, state.target_critic_params, config.tau),
    )
    info = {
        "critic_loss": q_loss,
        "value_loss": v_loss,
        "actor_loss": a_loss,
        "q_pred": jnp.mean(q_pred),
        "target_q": jnp.mean(y),
        "value": jnp.mean(v),
        "advantage": jnp.mean(advantage),
        "awr_weight": jnp.mean(weights),
        "finite": all_finite(q_loss, v_loss, a_loss, critic.params, actor.params, value.params),
    }
    return new_state, info


# ---------------------------------------------------------------------------------------------
# Acting, diagnostics, the switch.


def diagnostics(state: IQLState, batch: Batch) -> dict:
    """Mean Q(s, a_data), std over the critics, and ‖tanh(m(s)) − a_data‖ on dataset transitions."""
    obs, actions = batch["observations"], batch["actions"]
    q = state.critic.apply_fn(state.critic.params, obs, actions)  # (N, B)
    return ensemble_diagnostics(q, gaussian_mean_action(state, obs), actions)


def gaussian_sample(mean: jax.Array, log_std: jax.Array, key: jax.Array, clip: bool) -> jax.Array:
    """a ~ N(mean, σ²), clipped to [−1, 1] when ``clip``: (..., act) -> (..., act)."""
    sample = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    return jnp.clip(sample, -1.0, 1.0) if clip else sample


def explore(state: IQLState, observation: jax.Array, key: jax.Array, head: jax.Array, config: IQLConfig) -> jax.Array:
    """The data-collecting action: π's Gaussian sample, clipped only with ``clip_sample`` (PEX's
    ``IQL_online`` steps the environment with the sample as drawn)."""
    del head
    mean, log_std = state.actor.apply_fn(state.actor.params, observation)
    return gaussian_sample(mean, log_std, key, config.clip_sample)


def reset_target(state: Any, online: IQLConfig) -> Any:
    """The switch's rule for the target critics: copies of the critics with ``switch_target =
    "critic"`` (PEX's ``IQL_online``), else as pre-trained."""
    if online.switch_target == "critic":
        return state.replace(target_critic_params=state.critic.params)
    return state


def switch_to_online(state: IQLState, online: IQLConfig, optimizers: str = "restore") -> IQLState:
    """Offline → online: every network is kept and trained on with the same losses; the online
    config's learning rates (a constant actor rate, as PEX's online script) apply from here;
    ``optimizers`` restores or resets the Adam states (the method resets them: PEX's online
    script builds new optimisers); the target critics restart from the critics or are kept
    (``switch_target``)."""
    return reset_target(keep_networks(create_agent, state, online, optimizers), online)


LEARNER = Learner(
    name="iql",
    config_type=IQLConfig,
    state_type=IQLState,
    create=create_agent,
    update=update,
    eval_action=gaussian_mean_action,
    explore=explore,
    diagnostics=diagnostics,
    switch=switch_to_online,
    prepare=prepare,
)
