"""LAPO and LAPO-N: latent-variable advantage-weighted policy optimisation (Chen et al., NeurIPS
2022; official code pcchenxi/LAPO-offlienRL: branch ``main``, ``algos/algos_vae.py`` and
``main_d4rl.py``, offline; branch ``finetune``, ``algos/algos_vae_finetune.py``,
``algos/utils_finetune.py`` and ``main_d4rl_finetune.py``, online), the learner of ENOTO-LAPO
(docs/algorithms.md, "LAPO").

Networks: a CVAE over actions, q(z|s, a) and a ← D(s, z) (latent size 2|A|, prior N(0, I)); a
deterministic latent policy z = z_max · tanh(π(s)); N critics Q_i(s, a) and a value V(s); target
copies of all of them (D̄, π̄, Q̄, V̄). States and actions are z-scored with the dataset's
statistics, rewards scaled (r / max r of the dataset; × 100 on AntMaze). With
M_λ(q) = λ T(q) + (1 − λ) max_i q_i (T the target rule: the min over the N critics in LAPO),
``losses`` picks one of the official code's two updates, each in its order:

``main`` (the offline phase)::

    critics   Σ_i mean_b (Q_i(s, a) − y)²,  y = r + γ (1 − d) V(s')          (V online, no gradient)
    value     mean_b (V(s) − clip(M_λ(Q̄(s, ã)), v_min, v_max))²,  ã = D̄(s, π̄(s) + ε), ε ~ clip(N(0, 0.1²), ±0.2)
    CVAE      mean_b w_b (‖D(s, z) − a‖² + β KL(q(z|s, a) ‖ N(0, I))),  w = 0.9 if Â > 0 else 0.1,
              Â = r + γ (1 − d) M_λ(Q̄(s', D̄(s', π̄(s')))) − V(s)               (the updated V)
    policy    −mean_b Q_1(s, D̄(s, π(s)))
    targets   Q̄, V̄, π̄, D̄ ← τ · online + (1 − τ) · target;  acting with D̄(s, π(s))

``finetune`` (the online phase)::

    critics   y = r + γ (1 − d) V̄(s')                                        (the target V)
    value     as main with ε ~ clip(N(0, 0.2²), ±0.5), [v_min, v_max] ⊇ [r_min, r_max] / (1 − γ) of
              every reward the replay stored (running; fixed [0, 100] on AntMaze)
    CVAE      on the noisy data action ȧ = a + clip(N(0, 0.1²), ±0.3):  Â = T(Q̄(s, ȧ)) − V̄(s)
    policy    −mean_b Q_1(s, D(s, π(s)) + clip(N(0, 0.02²), ±0.05))           (the updated online D)
    targets   as main;  acting with D(s, π(s)), the online decoder

Online (ENOTO-LAPO) the finetune losses run with ``target_rule`` WeightedMinPair inside M_λ and Â,
SUNRISE's weights on the critics' TD errors (the std over the target critics at the policy's
next action), and UCB over K candidate actions decoded from the latent policy with noise on the
latent (or from prior samples).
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

from enoto.agents.base import Batch, ConfigBase, Learner, all_finite, ensemble_diagnostics, keep_networks, soft_update
from enoto.choices import SunriseWeighting, TargetRuleName
from enoto.ensemble import exploration, targets
from enoto.ensemble.networks import MLP, EnsembleCritic, ValueNetwork
from enoto.replay import buffer as replays

FINETUNE_NOISE = {"value_target": (0.2, 0.5), "data_action": (0.1, 0.3), "policy_action": (0.02, 0.05)}
"""(std, clip) of the finetune branch's three clipped Gaussian noises (``algos_vae_finetune.py``
lines 218, 238, 268): on π̄'s latent in V's target, on the data action the CVAE and Â read, on the
decoded action of the policy loss."""


@dataclasses.dataclass(frozen=True)
class LAPOConfig(ConfigBase):
    """Hyperparameters of LAPO / LAPO-N; defaults are the official scripts' (``main_d4rl.py``,
    ``main_d4rl_finetune.py``: the same values) and the paper's table (lr 2e-4, batch 512)."""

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
    """T of that λ-mix: the min over the N critics (LAPO), or another rule (``enoto.ensemble.targets``)."""
    losses: Literal["finetune", "main"] = "finetune"
    """Which official update runs: ``finetune`` (branch finetune, the online phase: critics on the
    target V, its own advantage and noises, a running clip of V's target, acting through the online
    decoder) or ``main`` (branch main, the offline phase; the methods set it offline). The default
    is the online phase's, as SAC-N's defaults are; configs without the field read ``main``."""
    target_noise: float = 0.1
    """Std of the noise on π̄'s latent in V's target of the ``main`` losses, clipped to
    ``2 · target_noise`` (``finetune`` uses its own, :data:`FINETUNE_NOISE`)."""
    reward_normalization: Literal["max_r", "max", "antmaze", "none"] = "max_r"
    """Rewards as the official code transforms them: r / max r of the dataset (``max_r``), r × 100
    (``antmaze``), or as they are; ``max`` is r / max |r| (enoto's earlier default, the same
    unless |min r| > max r; ``max_r`` falls back to it where max r <= 0, which the official
    division would flip or divide by). Resolved by :func:`prepare` into ``reward_scale``."""
    reward_scale: float = 1.0
    """Multiplier of the rewards (set from the dataset by :func:`prepare`)."""
    value_clip: tuple[float, float] | None = None
    """[v_min, v_max] of V's target; None leaves it unclipped. :func:`prepare` sets
    [r_min, r_max] / (1 − γ) of the scaled rewards ([0, 100] on AntMaze)."""
    normalize: bool = True
    """z-score states and actions with the dataset's statistics (the official code)."""
    observation_mean: tuple[float, ...] | None = None
    """The dataset's state means (obs,), set by :func:`prepare` (stored in the state too, for acting)."""
    observation_std: tuple[float, ...] | None = None
    """The dataset's state standard deviations (obs,), set by :func:`prepare`."""
    action_mean: tuple[float, ...] | None = None
    """The dataset's action means (act,), set by :func:`prepare`."""
    action_std: tuple[float, ...] | None = None
    """The dataset's action standard deviations (act,), set by :func:`prepare`."""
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
    act_online_decoder: bool = flax.struct.field(pytree_node=False, default=False)
    """Act through the online decoder D (``losses = "finetune"``) rather than D̄ (``main``)."""


def _latent_dim(config: LAPOConfig, action_dim: int) -> int:
    return config.latent_dim or 2 * action_dim


def _stats(config: LAPOConfig, observation_dim: int, action_dim: int) -> dict:
    def get(value, size, fill):
        return jnp.asarray(value if (value is not None and config.normalize) else np.full(size, fill), jnp.float32)

    return {
        "observation_mean": get(config.observation_mean, observation_dim, 0.0),
        "observation_std": get(config.observation_std, observation_dim, 1.0),
        "action_mean": get(config.action_mean, action_dim, 0.0),
        "action_std": get(config.action_std, action_dim, 1.0),
    }


def create_agent(key: jax.Array, observation_dim: int, action_dim: int, config: LAPOConfig) -> LAPOState:
    """Fresh networks and optimisers; every target starts equal to its network."""
    config.validate()
    latent = _latent_dim(config, action_dim)
    actor, critic = MLP(config.hidden_dims, latent), EnsembleCritic(config.num_critics, config.hidden_dims)
    value, vae = ValueNetwork(config.hidden_dims), CVAE(action_dim, latent, config.hidden_dims)
    k_actor, k_critic, k_value, k_vae, k_noise = jax.random.split(key, 5)
    obs, act = jnp.zeros((1, observation_dim)), jnp.zeros((1, action_dim))
    params = {
        "actor": actor.init(k_actor, obs),
        "critic": critic.init(k_critic, obs, act),
        "value": value.init(k_value, obs),
        "vae": vae.init(k_vae, obs, act, k_noise),
    }
    ts = lambda module, p, lr: TrainState.create(apply_fn=module.apply, params=p, tx=optax.adam(lr))  # noqa: E731
    return LAPOState(
        actor=ts(actor, params["actor"], config.actor_lr),
        critic=ts(critic, params["critic"], config.critic_lr),
        value=ts(value, params["value"], config.critic_lr),
        vae=ts(vae, params["vae"], config.vae_lr),
        target_actor_params=params["actor"],
        target_critic_params=params["critic"],
        target_value_params=params["value"],
        target_vae_params=params["vae"],
        stats=_stats(config, observation_dim, action_dim),
        step=jnp.zeros((), jnp.int32),
        observation_dim=observation_dim,
        action_dim=action_dim,
        max_latent=float(config.max_latent),
        act_online_decoder=config.losses == "finetune",
    )


def prepare(config: LAPOConfig, dataset: Any) -> LAPOConfig:
    """The data-dependent settings from the dataset: reward scale, V's clip, z-scoring statistics."""
    if dataset is None:
        if config.normalize or config.reward_normalization in ("max_r", "max"):
            raise ValueError("LAPO's normalisation needs the offline dataset")
        return config
    rewards = np.asarray(dataset.rewards, np.float64)
    by_magnitude = 1.0 / max(float(np.max(np.abs(rewards))), 1e-8)
    # r / max r; where max r <= 0 the official division flips every reward's sign or divides by 0: r / max |r|
    by_max = 1.0 / float(np.max(rewards)) if np.max(rewards) > 0 else by_magnitude
    scale = {"max_r": by_max, "max": by_magnitude, "antmaze": 100.0, "none": 1.0}[config.reward_normalization]
    if config.reward_normalization == "antmaze":
        clip = (0.0, 100.0)
    else:
        clip = (
            float(rewards.min() * scale / (1 - config.discount)),
            float(rewards.max() * scale / (1 - config.discount)),
        )
    stats: dict[str, Any] = {}
    if config.normalize:
        for name, arr in (("observation", dataset.observations), ("action", dataset.actions)):
            stats[f"{name}_mean"] = tuple(float(x) for x in np.mean(arr, 0))
            stats[f"{name}_std"] = tuple(float(x) + 1e-6 for x in np.std(arr, 0))
    return dataclasses.replace(config, reward_scale=scale, value_clip=config.value_clip or clip, **stats)


# ---------------------------------------------------------------------------------------------
# Losses: module-level pure functions with explicit arguments.


def value_target(q: jax.Array, value_lambda: float, rule: str, key: jax.Array | None = None) -> jax.Array:
    """M_λ(q) = λ T(q) + (1 − λ) max_i q_i over the N critics: (N, B) -> (B,)."""
    rule_key = cast(jax.Array, key)  # None only for the rules that draw nothing (they ignore it)
    return value_lambda * targets.get_target_rule(rule)(q, rule_key) + (1.0 - value_lambda) * jnp.max(q, axis=0)


def finetune_advantage(q: jax.Array, value: jax.Array, rule: str, key: jax.Array | None = None) -> jax.Array:
    """The finetune branch's Â = T(Q̄(s, ȧ)) − V̄(s): (N, B), (B,) -> (B,). T is the min over the
    critics there (``algos_vae_finetune.py`` lines 242-246; no λ-mix); ENOTO-LAPO's rule otherwise."""
    return targets.get_target_rule(rule)(q, cast(jax.Array, key)) - value  # None: a rule that draws nothing


def running_value_clip(
    clip: tuple[float, float], reward_min: jax.Array, reward_max: jax.Array, discount: float
) -> tuple[jax.Array, jax.Array]:
    """The finetune branch's bounds of V's target: [r_min, r_max] / (1 − γ) of every (scaled)
    reward in the replay, here never narrower than ``clip`` (the dataset's, from :func:`prepare`).
    Scalars -> (v_min, v_max)."""
    return (jnp.minimum(clip[0], reward_min / (1 - discount)), jnp.maximum(clip[1], reward_max / (1 - discount)))


def advantage_weights(advantage: jax.Array, expectile: float) -> jax.Array:
    """The CVAE's per-sample weight: ``expectile`` where Â > 0, 1 − ``expectile`` elsewhere. (B,) -> (B,)."""
    return jax.lax.stop_gradient(jnp.where(advantage > 0, expectile, 1.0 - expectile))


def cvae_loss(reconstruction, actions, mean, log_var, weights, kl_weight: float) -> jax.Array:
    """mean_b w_b (Σ_j (â_j − a_j)² + β KL(N(μ, σ²) ‖ N(0, I))): (B, act), (B, act), (B, z), (B, z), (B,) -> ()."""
    kl = -0.5 * jnp.sum(1.0 + log_var - mean**2 - jnp.exp(log_var), axis=-1)
    return jnp.mean(weights * (jnp.sum((reconstruction - actions) ** 2, axis=-1) + kl_weight * kl))


def critic_loss(q: jax.Array, y: jax.Array, weights: jax.Array) -> jax.Array:
    """Σ_i mean_b w_b (Q_i(s, a) − y_b)² (w: SUNRISE's weights, ones in LAPO): (N, B), (B,), (B,) -> ()."""
    return jnp.sum(jnp.mean(weights[None] * (q - y[None]) ** 2, axis=1))


def clipped_noise(key: jax.Array, shape: tuple[int, ...], std: float, clip: float) -> jax.Array:
    """clip(N(0, std²), ±clip) of ``shape``."""
    return jnp.clip(std * jax.random.normal(key, shape), -clip, clip)


# ---------------------------------------------------------------------------------------------
# The update: one function per official form, from shared steps.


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
    """One update of the official form ``config.losses`` (module docstring): branch main's
    (:func:`_update_main`) or branch finetune's (:func:`_update_finetune`)."""
    return (_update_finetune if config.losses == "finetune" else _update_main)(state, batch, key, config)


def _update_main(state: LAPOState, batch: Batch, key: jax.Array, config: LAPOConfig) -> tuple[LAPOState, dict]:
    """Branch main's step (``algos_vae.py``, ``Latent.train``): critics and V, CVAE, policy, then every target."""
    k_noise, k_vae, k_rule = jax.random.split(key, 3)
    obs, next_obs, actions = _normalise(state, batch)
    rewards = config.reward_scale * batch["rewards"]
    not_done = 1.0 - batch["terminals"]
    lo, hi = config.value_clip or (-jnp.inf, jnp.inf)

    y = jax.lax.stop_gradient(rewards + config.discount * not_done * state.value.apply_fn(state.value.params, next_obs))
    latent = _latent_dim(config, state.action_dim)
    noise = clipped_noise(k_noise, (obs.shape[0], latent), config.target_noise, 2 * config.target_noise)
    smoothed = _policy_action(state, state.target_actor_params, state.target_vae_params, obs, noise)
    q_smoothed = state.critic.apply_fn(state.target_critic_params, obs, smoothed)  # (N, B)
    v_target = jax.lax.stop_gradient(
        jnp.clip(value_target(q_smoothed, config.value_lambda, config.target_rule, k_rule), lo, hi)
    )
    next_actions = _policy_action(state, state.target_actor_params, state.target_vae_params, next_obs)
    q_next = state.critic.apply_fn(state.target_critic_params, next_obs, next_actions)  # (N, B)
    weights_td = exploration.sunrise_weights(q_next, config.sunrise_temperature, config.sunrise_weighting)  # (B,)
    critic, value, losses = _fit_critics_and_value(state, obs, actions, y, v_target, weights_td)

    advantage = (
        rewards
        + config.discount * not_done * value_target(q_next, config.value_lambda, config.target_rule, k_rule)
        - value.apply_fn(value.params, obs)
    )
    vae, losses["vae_loss"] = _fit_vae(
        state, obs, actions, advantage_weights(advantage, config.expectile), k_vae, config
    )
    actor, losses["actor_loss"] = _fit_actor(state, critic, state.target_vae_params, obs)
    return _finish(
        state,
        actor,
        critic,
        value,
        vae,
        config.tau,
        losses,
        {
            "target_q": jnp.mean(y),
            "advantage_positive": jnp.mean(advantage > 0),
            **exploration.sunrise_weight_stats(weights_td),
        },
    )


def _update_finetune(state: LAPOState, batch: Batch, key: jax.Array, config: LAPOConfig) -> tuple[LAPOState, dict]:
    """Branch finetune's step (``algos_vae_finetune.py``, ``Latent.train``, lines 203-283): the same
    order as main's, with the critics' target from V̄, its noises (:data:`FINETUNE_NOISE`), its
    advantage on the noisy data action, the policy through the updated online decoder, and V's
    clip widened by the replay's running reward range (:func:`_finetune_value_clip`)."""
    k_value, k_data, k_policy, k_vae, k_rule, k_adv = jax.random.split(key, 6)
    obs, next_obs, actions = _normalise(state, batch)
    rewards = config.reward_scale * batch["rewards"]
    not_done = 1.0 - batch["terminals"]
    lo, hi = _finetune_value_clip(config, batch)

    y = jax.lax.stop_gradient(
        rewards + config.discount * not_done * state.value.apply_fn(state.target_value_params, next_obs)
    )
    latent = _latent_dim(config, state.action_dim)
    noise = clipped_noise(k_value, (obs.shape[0], latent), *FINETUNE_NOISE["value_target"])
    smoothed = _policy_action(state, state.target_actor_params, state.target_vae_params, obs, noise)
    q_smoothed = state.critic.apply_fn(state.target_critic_params, obs, smoothed)  # (N, B)
    v_target = jax.lax.stop_gradient(
        jnp.clip(value_target(q_smoothed, config.value_lambda, config.target_rule, k_rule), lo, hi)
    )
    if config.sunrise_weighting == "none":
        weights_td = jnp.ones_like(rewards)
    else:  # ENOTO's addition: the std over the target critics at the policy's next action
        next_actions = _policy_action(state, state.target_actor_params, state.target_vae_params, next_obs)
        q_next = state.critic.apply_fn(state.target_critic_params, next_obs, next_actions)  # (N, B)
        weights_td = exploration.sunrise_weights(q_next, config.sunrise_temperature, config.sunrise_weighting)
    critic, value, losses = _fit_critics_and_value(state, obs, actions, y, v_target, weights_td)

    noisy = actions + clipped_noise(k_data, actions.shape, *FINETUNE_NOISE["data_action"])
    advantage = finetune_advantage(
        state.critic.apply_fn(state.target_critic_params, obs, noisy),
        state.value.apply_fn(state.target_value_params, obs),
        config.target_rule,
        k_adv,
    )
    vae, losses["vae_loss"] = _fit_vae(state, obs, noisy, advantage_weights(advantage, config.expectile), k_vae, config)
    policy_noise = clipped_noise(k_policy, actions.shape, *FINETUNE_NOISE["policy_action"])
    actor, losses["actor_loss"] = _fit_actor(state, critic, vae.params, obs, policy_noise)
    return _finish(
        state,
        actor,
        critic,
        value,
        vae,
        config.tau,
        losses,
        {
            "target_q": jnp.mean(y),
            "advantage_positive": jnp.mean(advantage > 0),
            **exploration.sunrise_weight_stats(weights_td),
            "value_clip_low": jnp.asarray(lo, jnp.float32),
            "value_clip_high": jnp.asarray(hi, jnp.float32),
        },
    )


def _finetune_value_clip(config: LAPOConfig, batch: Batch) -> tuple[float | jax.Array, float | jax.Array]:
    """V's bounds online: [0, 100] on AntMaze (the official code's), else :func:`running_value_clip`
    of the range :class:`RewardRangeReplay` hands each batch (``reward_min``, ``reward_max``: raw
    rewards, scaled here); ``config.value_clip`` alone for a batch without them."""
    clip = config.value_clip or (-jnp.inf, jnp.inf)
    if config.reward_normalization == "antmaze" or "reward_min" not in batch:
        return clip
    return running_value_clip(
        clip,
        config.reward_scale * jnp.min(batch["reward_min"]),
        config.reward_scale * jnp.max(batch["reward_max"]),
        config.discount,
    )


def _fit_critics_and_value(state: LAPOState, obs, actions, y, v_target, weights_td):
    """One Adam step of the critics on :func:`critic_loss` and one of V on mean_b (V(s) − target)²
    (the official code's one optimiser over both: Adam is per parameter and the losses share no
    parameter, so two optimisers step the same). Returns (critic, value, losses)."""

    def critic_loss_fn(params):
        q = state.critic.apply_fn(params, obs, actions)  # (N, B)
        return critic_loss(q, y, weights_td), q

    (q_loss, q_pred), q_grads = jax.value_and_grad(critic_loss_fn, has_aux=True)(state.critic.params)
    critic = state.critic.apply_gradients(grads=q_grads)
    v_loss, v_grads = jax.value_and_grad(lambda p: jnp.mean((state.value.apply_fn(p, obs) - v_target) ** 2))(
        state.value.params
    )
    value = state.value.apply_gradients(grads=v_grads)
    return critic, value, {"critic_loss": q_loss, "value_loss": v_loss, "q_pred": jnp.mean(q_pred)}


def _fit_vae(state: LAPOState, obs, actions, weights, key, config: LAPOConfig):
    """One Adam step of the CVAE on the weighted :func:`cvae_loss` of reconstructing ``actions``."""

    def vae_loss_fn(params):
        reconstruction, mean, log_var = state.vae.apply_fn(params, obs, actions, key)
        return cvae_loss(reconstruction, actions, mean, log_var, weights, config.kl_weight)

    vae_loss, vae_grads = jax.value_and_grad(vae_loss_fn)(state.vae.params)
    return state.vae.apply_gradients(grads=vae_grads), vae_loss


def _fit_actor(state: LAPOState, critic: TrainState, vae_params, obs, action_noise=None):
    """One Adam step of π on −mean_b Q_1(s, D(s, z_max tanh π(s)) + noise), Q_1 the updated first
    critic (the official code's) and D the decoder of ``vae_params``."""

    def actor_loss_fn(params):
        decoded = _policy_action(state, params, vae_params, obs)
        if action_noise is not None:
            decoded = decoded + action_noise
        return -jnp.mean(critic.apply_fn(critic.params, obs, decoded)[0])

    a_loss, a_grads = jax.value_and_grad(actor_loss_fn)(state.actor.params)
    return state.actor.apply_gradients(grads=a_grads), a_loss


def _finish(
    state: LAPOState, actor, critic, value, vae, tau: float, losses: dict, extra: dict
) -> tuple[LAPOState, dict]:
    """The updated networks, every target moved by τ, and the step's metrics."""
    new_state = state.replace(
        actor=actor,
        critic=critic,
        value=value,
        vae=vae,
        step=state.step + 1,
        target_actor_params=soft_update(actor.params, state.target_actor_params, tau),
        target_critic_params=soft_update(critic.params, state.target_critic_params, tau),
        target_value_params=soft_update(value.params, state.target_value_params, tau),
        target_vae_params=soft_update(vae.params, state.target_vae_params, tau),
    )
    finite = all_finite(
        losses["critic_loss"],
        losses["value_loss"],
        losses["vae_loss"],
        losses["actor_loss"],
        critic.params,
        value.params,
        vae.params,
        actor.params,
    )
    return new_state, {**losses, **extra, "finite": finite}


# ---------------------------------------------------------------------------------------------
# Acting, diagnostics, the switch.


def _to_env(state: LAPOState, action: jax.Array) -> jax.Array:
    return jnp.clip(action * state.stats["action_std"] + state.stats["action_mean"], -1.0, 1.0)


def _norm_obs(state: LAPOState, observation: jax.Array) -> jax.Array:
    return (observation - state.stats["observation_mean"]) / state.stats["observation_std"]


def _acting_decoder(state: LAPOState):
    """The decoder acting uses: D̄ (branch main's ``select_action``) or, after a switch to the
    ``finetune`` losses, the online D (branch finetune's)."""
    return state.vae.params if state.act_online_decoder else state.target_vae_params


def eval_action(state: LAPOState, observation: jax.Array) -> jax.Array:
    """D(s, z_max tanh π(s)) (D̄ or D, :func:`_acting_decoder`) in the environment's units,
    clipped to [−1, 1]. (obs,) or (B, obs)."""
    obs = _norm_obs(state, observation)
    return _to_env(state, _policy_action(state, state.actor.params, _acting_decoder(state), obs))


def explore(state: LAPOState, observation: jax.Array, key: jax.Array, head: jax.Array, config: LAPOConfig) -> jax.Array:
    """The policy's action (the official fine-tuning script collects with it), or UCB over K
    candidates decoded by the acting decoder."""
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
    candidates = state.vae.apply_fn(_acting_decoder(state), obs_k, z, method=CVAE.decode)  # (K, act), z-scored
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
    states are restored or reset (``optimizers``); the acting decoder becomes the online
    config's (the online D under ``losses = "finetune"``)."""
    return keep_networks(create_agent, state, online, optimizers)


class RewardRangeReplay(replays.Replay):
    """The uniform replay that also keeps the range of every reward it has stored, the dataset's
    included (the finetune branch's ``ReplayBuffer.min_r`` / ``max_r``, ``utils_finetune.py``
    lines 52-53, 101), and hands it to each batch as the columns ``reward_min`` and
    ``reward_max`` (raw rewards, (B,)) that the ``finetune`` losses clip V's target with. A
    resumed run reads the range off its saved buffer again."""

    def __init__(self, base: replays.Replay):
        super().__init__(base.buffer, base.rng, base.offline, base.offline_ratio, base.episode_discount)
        stored = [base.buffer.arrays["rewards"][: len(base.buffer)]]
        if self.offline is not None:
            stored.append(np.asarray(self.offline["rewards"]))
        everything = np.concatenate(stored)
        self.reward_min = float(np.min(everything)) if everything.size else np.inf
        self.reward_max = float(np.max(everything)) if everything.size else -np.inf

    def add(self, observation, action, reward, next_observation, terminal) -> None:
        super().add(observation, action, reward, next_observation, terminal)
        self.reward_min, self.reward_max = min(self.reward_min, float(reward)), max(self.reward_max, float(reward))

    def sample(self, batch_size: int):
        batch, handle = super().sample(batch_size)
        size = len(batch["rewards"])
        return {
            **batch,
            "reward_min": np.full(size, self.reward_min, np.float32),
            "reward_max": np.full(size, self.reward_max, np.float32),
        }, handle


def make_replay(
    config: LAPOConfig,
    run: replays.BufferSettings,
    observation_dim: int,
    action_dim: int,
    arrays: dict | None,
    rng: np.random.Generator,
    saved: dict | None = None,
) -> replays.Replay:
    """The uniform replay; with the ``finetune`` losses, one that tracks the reward range
    (:class:`RewardRangeReplay`)."""
    replay = replays.uniform_replay(config, run, observation_dim, action_dim, arrays, rng, saved)
    return RewardRangeReplay(replay) if config.losses == "finetune" else replay


LEARNER = Learner(
    name="lapo",
    config_type=LAPOConfig,
    state_type=LAPOState,
    create=create_agent,
    update=update,
    eval_action=eval_action,
    explore=explore,
    diagnostics=diagnostics,
    switch=switch_to_online,
    prepare=prepare,
    make_replay=make_replay,
)
