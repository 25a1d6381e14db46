"""LAPO and LAPO-N: latent-variable advantage-weighted policy optimisation (Chen et al., NeurIPS
2022; official code pcchenxi/LAPO-offlienRL, ``algos/algos_vae.py`` and ``main_d4rl.py``), the
offline learner of ENOTO-LAPO (docs/algorithms.md, "LAPO").

Networks: a CVAE over actions, q(z|s, a) and a ← D(s, z) (latent size 2|A|, prior N(0, I)); a
deterministic latent policy z = z_max · tanh(π(s)); N critics Q_i(s, a) and a value V(s); target
copies of all of them (D̄, π̄, Q̄). States and actions are z-scored with the dataset's statistics,
rewards scaled (×100 on AntMaze, r / max r elsewhere). With M_λ(q) = λ T(q) + (1 − λ) max_i q_i
(T the target rule: the min over the N critics in LAPO), each update, in the official order:

    critics   Σ_i mean_b (Q_i(s, a) − y)²,  y = r + γ (1 − d) V(s')          (V online, no gradient)
    value     mean_b (V(s) − clip(M_λ(Q̄(s, ã)), v_min, v_max))²,  ã = D̄(s, π̄(s) + ε), ε ~ clip(N(0, 0.1²), ±0.2)
    CVAE      mean_b w_b (‖D(s, z) − a‖² + β KL(q(z|s, a) ‖ N(0, I))),  w = 0.9 if Â > 0 else 0.1,
              Â = r + γ (1 − d) M_λ(Q̄(s', D̄(s', π̄(s')))) − V(s)               (the updated V)
    policy    −mean_b Q_1(s, D̄(s, π(s)))
    targets   Q̄, V̄, π̄, D̄ ← τ · online + (1 − τ) · target

Online (ENOTO-LAPO) the same losses run with ``target_rule`` WeightedMinPair inside M_λ,
SUNRISE's weights on the critics' TD errors (the std over the target critics at the policy's
next action), and UCB over K candidate actions decoded from the latent policy with noise on the
latent (or from prior samples).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import flax.linen as nn
import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.training.train_state import TrainState

from enoto import exploration, targets
from enoto.agents.base import (Batch, ConfigBase, Learner, all_finite, ensemble_diagnostics, keep_networks,
                                  soft_update)
from enoto.choices import SunriseWeighting, TargetRuleName
from enoto.networks import MLP, EnsembleCritic, ValueNetwork


@dataclasses.dataclass(frozen=True)
class LAPOConfig(ConfigBase):
    """Hyperparameters of LAPO / LAPO-N; defaults are the official script's (``main_d4rl.py``)
    and the paper's table (lr 2e-4, batch 512)."""

    num_critics: int = 2
    """N, the Q-networks (2: LAPO; 10: LAPO-N)."""
    hidden_dims: tuple[int, ...] = (256, 256, 256)
    """Hidden layer widths of every network."""
    actor_lr: float = 2e-4
    """Adam learning rate of the latent policy."""
    critic_lr: float = 2e-4
    """Adam learning rate of the critics and of V (one optimiser in the official code)."""
    vae_lr: float = 2e-4
    """Adam learning rate of the CVAE."""
    batch_size: int = 512
    """Transitions per gradient step."""
    latent_dim: int | None = None
    """Size of z; None means 2 |A|."""
    max_latent: float = 2.0
    """z_max of the latent policy z = z_max tanh(·) (and the clip of prior samples)."""
    expectile: float = 0.9
    """w of a positive advantage in the CVAE's weights (1 − w for the rest)."""
    kl_weight: float = 1.0
    """β of the CVAE's KL term (official: 1; maze2d 0.3)."""
    value_lambda: float = 1.0
    """λ of V's target λ T(Q̄) + (1 − λ) max Q̄ (official: 1; AntMaze 0.7)."""
    target_rule: TargetRuleName = "min"
    """T of that λ-mix: the min over the N critics (LAPO), or another rule (``enoto.targets``)."""
    target_noise: float = 0.1
    """Std of the noise on π̄'s latent in V's target, clipped to ``2 · target_noise``."""
    reward_normalization: Literal["max", "antmaze", "none"] = "max"
    """Rewards as the official code transforms them: r / max r of the dataset, r × 100 (AntMaze),
    or as they are; resolved by :func:`prepare` into ``reward_scale``."""
    reward_scale: float = 1.0
    """Multiplier of the rewards (set from the dataset by :func:`prepare`)."""
    value_clip: tuple[float, float] | None = None
    """[v_min, v_max] of V's target; None leaves it unclipped. :func:`prepare` sets
    [r_min, r_max] / (1 − γ) of the scaled rewards ([0, 100] on AntMaze)."""
    normalize: bool = True
    """z-score states and actions with the dataset's statistics (the official code)."""
    observation_mean: tuple[float, ...] | None = None
    """Statistics of the z-scoring, set by :func:`prepare` (stored in the state too, for acting)."""
    observation_std: tuple[float, ...] | None = None
    action_mean: tuple[float, ...] | None = None
    action_std: tuple[float, ...] | None = None
    sunrise_weighting: SunriseWeighting = "none"
    """SUNRISE's weighted backup on the critics' TD errors (ENOTO-LAPO online)."""
    sunrise_temperature: float = 10.0
    """T_w of the SUNRISE weight."""
    exploration: Literal["none", "ucb"] = "none"
    """Data-collecting action: the policy's (official) or UCB over decoded candidates."""
    ucb_lambda: float = 10.0
    """λ of the UCB score mean + λ·std."""
    ucb_candidates: Literal["latent_noise", "prior"] = "latent_noise"
    """Where UCB's K candidates come from: D̄(s, π(s) + ε) with ε ~ N(0, ``latent_noise``²), or
    D̄(s, z) with z drawn from the CVAE's prior N(0, I) clipped to ±z_max."""
    latent_noise: float = 0.2
    """Std of the latent noise of UCB's candidates."""
    num_candidates: int | None = None
    """K; None means K = num_critics."""

    def validate(self) -> None:
        self.validate_common()
        if self.target_rule in targets.NEEDS_PAIRS and self.num_critics < 2:
            raise ValueError(f"target_rule {self.target_rule!r} needs num_critics >= 2, got {self.num_critics}")
        if not 0 <= self.value_lambda <= 1 or not 0 < self.expectile < 1:
            raise ValueError("value_lambda must be in [0, 1] and expectile in (0, 1)")


class CVAE(nn.Module):
    """q(z|s, a) = N(μ, σ²) and the decoder a = D(s, z) (linear output: actions are z-scored)."""

    action_dim: int
    latent_dim: int
    hidden_dims: tuple[int, ...]

    def setup(self):
        self.encoder = MLP(self.hidden_dims, 2 * self.latent_dim)
        self.decoder = MLP(self.hidden_dims, self.action_dim)

    def __call__(self, observations, actions, key):
        """(reconstruction, μ, log σ²) of a batch: (B, act), (B, z), (B, z)."""
        mean, log_var = jnp.split(self.encoder(jnp.concatenate([observations, actions], -1)), 2, axis=-1)
        z = mean + jnp.exp(0.5 * log_var) * jax.random.normal(key, mean.shape)
        return self.decode(observations, z), mean, log_var

    def decode(self, observations, z):
        return self.decoder(jnp.concatenate([observations, z], -1))


class LAPOState(flax.struct.PyTreeNode):
    """The networks, their targets, and the data statistics acting needs."""

    actor: TrainState
    critic: TrainState
    value: TrainState
    vae: TrainState
    target_actor_params: Any
    target_critic_params: Any
    target_value_params: Any
    target_vae_params: Any
    stats: dict
    """observation_mean/std (obs,), action_mean/std (act,): the z-scoring."""
    step: jax.Array
    observation_dim: int = flax.struct.field(pytree_node=False, default=0)
    action_dim: int = flax.struct.field(pytree_node=False, default=0)
    max_latent: float = flax.struct.field(pytree_node=False, default=2.0)
    """z_max, which acting needs without the config."""


def _latent_dim(config: LAPOConfig, action_dim: int) -> int:
    return config.latent_dim or 2 * action_dim


def _stats(config: LAPOConfig, observation_dim: int, action_dim: int) -> dict:
    def get(value, size, fill):
        return jnp.asarray(value if (value is not None and config.normalize) else np.full(size, fill), jnp.float32)

    return {"observation_mean": get(config.observation_mean, observation_dim, 0.0),
            "observation_std": get(config.observation_std, observation_dim, 1.0),
            "action_mean": get(config.action_mean, action_dim, 0.0),
            "action_std": get(config.action_std, action_dim, 1.0)}


def create_agent(key: jax.Array, observation_dim: int, action_dim: int, config: LAPOConfig) -> LAPOState:
    """Fresh networks and optimisers; every target starts equal to its network."""
    config.validate()
    latent = _latent_dim(config, action_dim)
    actor, critic = MLP(config.hidden_dims, latent), EnsembleCritic(config.num_critics, config.hidden_dims)
    value, vae = ValueNetwork(config.hidden_dims), CVAE(action_dim, latent, config.hidden_dims)
    k_actor, k_critic, k_value, k_vae, k_noise = jax.random.split(key, 5)
    obs, act = jnp.zeros((1, observation_dim)), jnp.zeros((1, action_dim))
    params = {"actor": actor.init(k_actor, obs), "critic": critic.init(k_critic, obs, act),
              "value": value.init(k_value, obs), "vae": vae.init(k_vae, obs, act, k_noise)}
    ts = lambda module, p, lr: TrainState.create(apply_fn=module.apply, params=p, tx=optax.adam(lr))  # noqa: E731
    return LAPOState(
        actor=ts(actor, params["actor"], config.actor_lr), critic=ts(critic, params["critic"], config.critic_lr),
        value=ts(value, params["value"], config.critic_lr), vae=ts(vae, params["vae"], config.vae_lr),
        target_actor_params=params["actor"], target_critic_params=params["critic"],
        target_value_params=params["value"], target_vae_params=params["vae"],
        stats=_stats(config, observation_dim, action_dim), step=jnp.zeros((), jnp.int32),
        observation_dim=observation_dim, action_dim=action_dim, max_latent=float(config.max_latent))


def prepare(config: LAPOConfig, dataset: Any) -> LAPOConfig:
    """The data-dependent settings from the dataset: reward scale, V's clip, z-scoring statistics."""
    if dataset is None:
        if config.normalize or config.reward_normalization == "max":
            raise ValueError("LAPO's normalisation needs the offline dataset")
        return config
    rewards = np.asarray(dataset.rewards, np.float64)
    scale = {"max": 1.0 / max(float(np.max(np.abs(rewards))), 1e-8), "antmaze": 100.0, "none": 1.0}[config.reward_normalization]
    if config.reward_normalization == "antmaze":
        clip = (0.0, 100.0)
    else:
        clip = (float(rewards.min() * scale / (1 - config.discount)), float(rewards.max() * scale / (1 - config.discount)))
    stats = {}
    if config.normalize:
        for name, arr in (("observation", dataset.observations), ("action", dataset.actions)):
            stats[f"{name}_mean"] = tuple(float(x) for x in np.mean(arr, 0))
            stats[f"{name}_std"] = tuple(float(x) + 1e-6 for x in np.std(arr, 0))
    return dataclasses.replace(config, reward_scale=scale, value_clip=config.value_clip or clip, **stats)


# ---------------------------------------------------------------------------------------------
# Losses: module-level pure functions with explicit arguments.


def value_target(q: jax.Array, value_lambda: float, rule: str, key: jax.Array | None = None) -> jax.Array:
    """M_λ(q) = λ T(q) + (1 − λ) max_i q_i over the N critics: (N, B) -> (B,)."""
    return value_lambda * targets.get_target_rule(rule)(q, key) + (1.0 - value_lambda) * jnp.max(q, axis=0)


def advantage_weights(advantage: jax.Array, expectile: float) -> jax.Array:
    """The CVAE's per-sample weight: ``expectile`` where Â > 0, 1 − ``expectile`` elsewhere. (B,) -> (B,)."""
    return jax.lax.stop_gradient(jnp.where(advantage > 0, expectile, 1.0 - expectile))


def cvae_loss(reconstruction, actions, mean, log_var, weights, kl_weight: float) -> jax.Array:
    """mean_b w_b (Σ_j (â_j − a_j)² + β KL(N(μ, σ²) ‖ N(0, I))): (B, act), (B, act), (B, z), (B, z), (B,) -> ()."""
    kl = -0.5 * jnp.sum(1.0 + log_var - mean**2 - jnp.exp(log_var), axis=-1)
    return jnp.mean(weights * (jnp.sum((reconstruction - actions) ** 2, axis=-1) + kl_weight * kl))


# ---------------------------------------------------------------------------------------------
# The update.


def _normalise(state: LAPOState, batch: Batch) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The batch's states, next states and actions, z-scored with the dataset's statistics."""
    actions = (batch["actions"] - state.stats["action_mean"]) / state.stats["action_std"]
    return _norm_obs(state, batch["observations"]), _norm_obs(state, batch["next_observations"]), actions


def _policy_action(state: LAPOState, actor_params, vae_params, obs: jax.Array, noise=None):
    """D(s, z_max tanh π(s) + noise) in z-scored action units."""
    z = state.max_latent * jnp.tanh(state.actor.apply_fn(actor_params, obs))
    if noise is not None:
        z = z + noise
    return state.vae.apply_fn(vae_params, obs, z, method=CVAE.decode)


def update(state: LAPOState, batch: Batch, key: jax.Array, config: LAPOConfig) -> tuple[LAPOState, dict]:
    """One step of critics and V, CVAE, policy (the official order), then every target."""
    k_noise, k_vae, k_rule = jax.random.split(key, 3)
    obs, next_obs, actions = _normalise(state, batch)
    rewards = config.reward_scale * batch["rewards"]
    not_done = 1.0 - batch["terminals"]
    lo, hi = config.value_clip or (-jnp.inf, jnp.inf)

    y = jax.lax.stop_gradient(rewards + config.discount * not_done * state.value.apply_fn(state.value.params, next_obs))
    latent = _latent_dim(config, state.action_dim)
    noise = jnp.clip(config.target_noise * jax.random.normal(k_noise, (obs.shape[0], latent)),
                     -2 * config.target_noise, 2 * config.target_noise)
    smoothed = _policy_action(state, state.target_actor_params, state.target_vae_params, obs, noise)
    q_smoothed = state.critic.apply_fn(state.target_critic_params, obs, smoothed)  # (N, B)
    v_target = jax.lax.stop_gradient(jnp.clip(value_target(q_smoothed, config.value_lambda, config.target_rule, k_rule), lo, hi))
    next_actions = _policy_action(state, state.target_actor_params, state.target_vae_params, next_obs)
    q_next = state.critic.apply_fn(state.target_critic_params, next_obs, next_actions)  # (N, B)
    weights_td = exploration.sunrise_weights(q_next, config.sunrise_temperature, config.sunrise_weighting)  # (B,)

    def critic_loss_fn(params):
        q = state.critic.apply_fn(params, obs, actions)  # (N, B)
        return jnp.sum(jnp.mean(weights_td[None] * (q - y[None]) ** 2, axis=1)), q

    (q_loss, q_pred), q_grads = jax.value_and_grad(critic_loss_fn, has_aux=True)(state.critic.params)
    critic = state.critic.apply_gradients(grads=q_grads)
    v_loss, v_grads = jax.value_and_grad(
        lambda p: jnp.mean((state.value.apply_fn(p, obs) - v_target) ** 2))(state.value.params)
    value = state.value.apply_gradients(grads=v_grads)

    advantage = (rewards + config.discount * not_done * value_target(q_next, config.value_lambda, config.target_rule, k_rule)
                 - value.apply_fn(value.params, obs))
    weights = advantage_weights(advantage, config.expectile)

    def vae_loss_fn(params):
        reconstruction, mean, log_var = state.vae.apply_fn(params, obs, actions, k_vae)
        return cvae_loss(reconstruction, actions, mean, log_var, weights, config.kl_weight)

    vae_loss, vae_grads = jax.value_and_grad(vae_loss_fn)(state.vae.params)
    vae = state.vae.apply_gradients(grads=vae_grads)

    def actor_loss_fn(params):
        decoded = _policy_action(state, params, state.target_vae_params, obs)
        return -jnp.mean(critic.apply_fn(critic.params, obs, decoded)[0])  # Q_1, the official code's

    a_loss, a_grads = jax.value_and_grad(actor_loss_fn)(state.actor.params)
    actor = state.actor.apply_gradients(grads=a_grads)
    tau = config.tau
    new_state = state.replace(
        actor=actor, critic=critic, value=value, vae=vae, step=state.step + 1,
        target_actor_params=soft_update(actor.params, state.target_actor_params, tau),
        target_critic_params=soft_update(critic.params, state.target_critic_params, tau),
        target_value_params=soft_update(value.params, state.target_value_params, tau),
        target_vae_params=soft_update(vae.params, state.target_vae_params, tau))
    info = {"critic_loss": q_loss, "value_loss": v_loss, "vae_loss": vae_loss, "actor_loss": a_loss,
            "q_pred": jnp.mean(q_pred), "target_q": jnp.mean(y), "advantage_positive": jnp.mean(advantage > 0),
            "sunrise_weight": jnp.mean(weights_td),
            "finite": all_finite(q_loss, v_loss, vae_loss, a_loss, critic.params, value.params, vae.params, actor.params)}
    return new_state, info


# ---------------------------------------------------------------------------------------------
# Acting, diagnostics, the switch.


def _to_env(state: LAPOState, action: jax.Array) -> jax.Array:
    return jnp.clip(action * state.stats["action_std"] + state.stats["action_mean"], -1.0, 1.0)


def _norm_obs(state: LAPOState, observation: jax.Array) -> jax.Array:
    return (observation - state.stats["observation_mean"]) / state.stats["observation_std"]


def eval_action(state: LAPOState, observation: jax.Array) -> jax.Array:
    """D̄(s, z_max tanh π(s)) in the environment's units, clipped to [−1, 1]. (obs,) or (B, obs)."""
    obs = _norm_obs(state, observation)
    return _to_env(state, _policy_action(state, state.actor.params, state.target_vae_params, obs))


def explore(state: LAPOState, observation: jax.Array, key: jax.Array, head: jax.Array, config: LAPOConfig) -> jax.Array:
    """The policy's action (the official code collects with it), or UCB over K decoded candidates."""
    del head
    if config.exploration == "none":
        return eval_action(state, observation)
    obs = _norm_obs(state, observation)
    k = config.num_candidates or config.num_critics
    latent = _latent_dim(config, state.action_dim)
    obs_k = jnp.broadcast_to(obs, (k, obs.shape[-1]))
    if config.ucb_candidates == "prior":
        z = jnp.clip(jax.random.normal(key, (k, latent)), -config.max_latent, config.max_latent)
    else:
        z = config.max_latent * jnp.tanh(state.actor.apply_fn(state.actor.params, obs_k))
        z = z + config.latent_noise * jax.random.normal(key, z.shape)
    candidates = state.vae.apply_fn(state.target_vae_params, obs_k, z, method=CVAE.decode)  # (K, act), z-scored
    q = state.critic.apply_fn(state.critic.params, obs_k, candidates)  # (N, K)
    return _to_env(state, exploration.ucb_select(candidates, q, config.ucb_lambda, 1))


def diagnostics(state: LAPOState, batch: Batch) -> dict:
    """Mean Q(s, a_data) and its std over the critics (z-scored inputs), and the distance of the
    evaluation action to the data's action (environment units)."""
    obs, _, actions = _normalise(state, batch)
    q = state.critic.apply_fn(state.critic.params, obs, actions)  # (N, B)
    return ensemble_diagnostics(q, eval_action(state, batch["observations"]), batch["actions"])


def switch_to_online(state: LAPOState, online: LAPOConfig, optimizers: str = "restore") -> LAPOState:
    """Offline → online: every network, target and the data statistics carry over; the Adam
    states are restored or reset (``optimizers``)."""
    return keep_networks(create_agent, state, online, optimizers)


LEARNER = Learner(
    name="lapo", config_type=LAPOConfig, state_type=LAPOState, create=create_agent, update=update,
    eval_action=eval_action, explore=explore, diagnostics=diagnostics, switch=switch_to_online, prepare=prepare,
)
