"""SAC-N and CQL-N: soft actor-critic with an N-member critic ensemble, and its conservative
offline variant (docs/algorithms.md, "SAC-N" and "CQL-N"). One code path: CQL-N is SAC-N with
``conservative_weight`` β > 0.

Critic target (``backup``):
    soft (SAC):               y = r + γ (1 − d) (T({Q̄_i(s', a')}_i) − α log π(a'|s')), a' ~ π(·|s')
    deterministic (CQL's):    y = r + γ (1 − d) T({Q̄_i(s', tanh μ(s'))}_i)
    sampled (CORL's Cal-QL):  y = r + γ (1 − d) T({Q̄_i(s', a')}_i), a' ~ π(·|s'), no entropy term
    max (Cal-QL's own code):  y = r + γ (1 − d) max_k T({Q̄_i(s', a'_k)}_i), a'_k ~ π(·|s'), k = 1..n
Critic loss:
    Σ_i mean_batch w · (Q_i(s, a) − y)²  +  β · R_i { mean_batch[ logsumexp_k {…} − Q_i(s, a) ] }
where T is a target rule (``enoto.ensemble.targets``), w the SUNRISE weight (``enoto.ensemble.exploration``;
w = 1 without SUNRISE), and the second term is CQL's conservative penalty (only when β > 0),
reduced over members by R = mean (``conservative_reduction``, the reference code: each member's
penalty weighs β/N) or sum (each member's weighs β). Cal-QL (``cql_lower_bound``) replaces the
policy actions' Q values in the logsumexp by max(Q, G), G the data transition's return-to-go.
Actor loss: mean_batch[α log π(a|s) − min_i Q_i(s, a)], a ~ π(·|s) reparameterised, against the
critics after their step (``actor_q_params="updated"``) or before it (``"previous"``, CORL's).
Temperature loss (``temperature_loss_form``): α · mean_batch[−log π(a|s) − H̄] (d3rlpy 1.x) or
log α · mean_batch[−log π(a|s) − H̄] (CORL's), target entropy H̄ = −|A|.
With ``normalize_observations`` every network sees (s − μ)/σ, μ and σ the dataset's (CORL's
Cal-QL); the replay keeps the environment's observations.
Order of one update (``temperature_order``): first (the reference code, d3rlpy 1.x's
``_update``) steps α on a fresh a ~ π(·|s), then the critics and the actor use the new α;
last (rlkit's and CORL's use of α) steps the critics and the
actor with α from before the update, then α on the actor step's log π.

Departures from the reference code (E2O, a d3rlpy 1.x fork), each deliberate and listed in
docs/algorithms.md:
- The CQL Lagrange multiplier is not represented at all: the reference code keeps it fixed
  (learning rate 0, value 1), so the penalty is multiplied by the constant β.
- ``sunrise_weighting="sample"`` (SUNRISE as the paper describes it) is the default online;
  the reference code's one-scalar-per-batch weight is ``"batch"``.
- UCB action selection is implemented and used when ``exploration="ucb"`` (an option: the
  released E2O online script never reaches its UCB code path, and ``enoto-cql`` samples π as it does).
- The ``batch`` SUNRISE weight draws its N fresh next actions with enoto's own keys.

The agent is an immutable pytree (:class:`AgentState`); every step is a pure function of the
state, a batch and a PRNG key, jit-compiled with the frozen config as a static argument.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Literal

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.training.train_state import TrainState

from enoto.agents.base import Batch, ConfigBase, Learner, all_finite, ensemble_diagnostics, keep_networks, soft_update
from enoto.choices import Exploration, SunriseWeighting, TargetRuleName
from enoto.data.dataset import returns_to_go
from enoto.ensemble import exploration, targets
from enoto.ensemble.networks import (
    EnsembleCritic,
    TanhGaussianActor,
    Temperature,
    deterministic_action,
    tanh_gaussian_sample,
)
from enoto.replay import buffer as replays


@dataclasses.dataclass(frozen=True)
class SACNConfig(ConfigBase):
    """Hyperparameters of SAC-N / CQL-N. Defaults are the paper's and the reference code's
    (docs/algorithms.md, "Hyperparameters"); the CQL methods set ``backup="deterministic"``."""

    num_critics: int = 10
    """N, the number of Q-networks in the ensemble."""
    hidden_dims: tuple[int, ...] = (256, 256, 256)
    """Hidden layer widths of the actor and of every critic (unless ``critic_hidden_layers``)."""
    critic_hidden_layers: int | None = None
    """Number of each critic's hidden layers, each as wide as ``hidden_dims[0]``; None means the
    critics take ``hidden_dims`` as the actor does. CORL's Cal-QL: 2 (``q_n_hidden_layers``),
    its actor 3."""
    actor_lr: float = 3e-5
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the critics."""
    temperature_lr: float = 1e-4
    """Adam learning rate of log α."""
    temperature_order: Literal["first", "last"] = "first"
    """When α takes its step: first, on a fresh sample a ~ π(·|s), so the critic target and the
    actor loss use the new α (the reference code, d3rlpy 1.x); or last, after the actor, on the
    actor step's log π, the critics and the actor using α from before the update (the behaviour
    SAC of ``enoto data make``; CORL's Cal-QL)."""
    temperature_loss_form: Literal["alpha", "log_alpha"] = "alpha"
    """The temperature loss's factor: α · mean[−log π − H̄] (the reference code, d3rlpy 1.x) or
    log α · mean[−log π − H̄] (CORL's Cal-QL, ``−log α · (log π + H̄)``): the same sign of gradient
    on log α, scaled by α or not."""
    actor_q_params: Literal["updated", "previous"] = "updated"
    """The critics the actor loss reads: after this update's critic step (the reference code,
    d3rlpy 1.x) or before it (CORL's Cal-QL, whose losses are all computed before any step)."""
    batch_size: int = 256
    """Transitions per gradient step."""
    initial_temperature: float = 1.0
    """α at initialisation."""
    target_entropy: float | None = None
    """H̄ of the temperature loss; None means −|A|."""
    target_rule: TargetRuleName = "min"
    """Ensemble target rule T of the Bellman target (docs/algorithms.md, "Target rules")."""
    actor_q_reduction: Literal["min", "mean"] = "min"
    """How the actor loss reduces the ensemble: min (reference code) or mean (REDQ, RLPD)."""
    conservative_weight: float = 0.0
    """CQL's β. 0 gives SAC-N; the paper's CQL-N uses 5."""
    cql_num_samples: int = 10
    """n, the action samples per kind (uniform, π(·|s), π(·|s')) in CQL's logsumexp."""
    conservative_reduction: Literal["mean", "sum"] = "mean"
    """How CQL's penalty is reduced over the N members: mean (the reference code, d3rlpy 1.x:
    each member's penalty weighs β/N while its TD term weighs 1) or sum (each weighs β; d3rlpy
    2.x)."""
    backup: Literal["soft", "deterministic", "sampled", "max"] = "soft"
    """Bellman backup of the critic target: soft (SAC's, with a' ~ π(·|s') and the entropy term),
    deterministic (CQL's ``soft_q_backup=False``: a' = tanh μ(s'), no entropy term), sampled
    (a' ~ π(·|s'), no entropy term; CORL's Cal-QL, ``backup_entropy=False``) or max (the largest
    target over ``cql_num_samples`` actions a'_k ~ π(·|s'), no entropy term; Cal-QL's own code's
    ``cql_max_target_backup``). SAC-N uses soft; the CQL methods set deterministic, offline and
    wherever CQL is kept online."""
    cql_lower_bound: Literal["none", "returns_to_go"] = "none"
    """Cal-QL: bound the conservative term's Q values of policy actions below by the data
    transition's Monte-Carlo return-to-go (batch key ``returns_to_go``); none is CQL."""
    normalize_observations: bool = False
    """Feed every network (s − μ)/σ, with μ and σ (+ 10⁻³) the dataset's per-feature mean and
    std, resolved by :func:`prepare` (CORL's Cal-QL ``normalize``)."""
    observation_mean: tuple[float, ...] | None = None
    """μ of ``normalize_observations``, set by :func:`prepare` (and held by the state, for acting)."""
    observation_std: tuple[float, ...] | None = None
    """σ of ``normalize_observations``, set by :func:`prepare`."""
    sunrise_weighting: SunriseWeighting = "none"
    """SUNRISE weighted Bellman backup: per transition, one scalar per batch, or off."""
    sunrise_batch_samples: int | None = None
    """The ``batch`` weight's std: the mean over this many fresh draws a'_j ~ π(·|s') of the std
    over members of the batch-mean target value (None: N draws, the reference code); 0 takes the
    backup's own next action instead."""
    sunrise_temperature: float = 10.0
    """T_w of the SUNRISE weight (reference code 10; SUNRISE's own code 20)."""
    exploration: Exploration = "none"
    """Action selection while collecting data (docs/algorithms.md, "Exploration"): sample from
    π; SUNRISE's UCB over K candidates; Bootstrapped DQN (one member per episode picks among K
    candidates); or OAC's optimistic shift of π's mean."""
    ucb_lambda: float = 10.0
    """λ of the UCB score mean + λ·std (reference code 10; SUNRISE's default 0)."""
    ucb_std_ddof: int = 1
    """Delta degrees of freedom of UCB's std over members: 1, the reference's ``torch.std``
    (0: ``np.std``'s). The SUNRISE weight's std always uses 0 (``np.std``)."""
    num_candidates: int | None = None
    """K candidate actions drawn from π for UCB and Bootstrapped DQN; None means K = num_critics
    (reference code)."""
    oac_beta_ub: float = 4.66
    """OAC's β_UB of the upper bound Q_UB = mean_i Q_i + β_UB std_i Q_i (OAC's published value)."""
    oac_delta: float = 23.53
    """OAC's δ, the KL radius of the optimistic shift (OAC's published value)."""
    bootstrap_masks: bool = False
    """SUNRISE's bootstrap masks: each stored transition carries a Bernoulli(0.5) mask per member
    (at least one on) and member i learns only from its masked-in samples."""

    def validate(self) -> None:
        """Raise ValueError naming the field when a setting cannot work."""
        self.validate_common()
        if self.target_rule in targets.NEEDS_PAIRS and self.num_critics < 2:
            raise ValueError(f"target_rule {self.target_rule!r} needs num_critics >= 2, got {self.num_critics}")
        if self.backup == "max" and (
            self.sunrise_weighting == "sample"
            or (self.sunrise_weighting == "batch" and self.sunrise_batch_samples == 0)
        ):
            raise ValueError(
                "backup 'max' has no single next action for the SUNRISE weight; set sunrise_weighting=none"
            )
        if (self.sunrise_batch_samples or 0) < 0 or (
            self.critic_hidden_layers is not None and self.critic_hidden_layers < 1
        ):
            raise ValueError("sunrise_batch_samples must be >= 0 and critic_hidden_layers >= 1 (or None)")
        if self.ucb_std_ddof not in (0, 1) or (
            self.ucb_std_ddof == 1 and self.exploration == "ucb" and self.num_critics < 2
        ):
            raise ValueError(f"ucb_std_ddof must be 0 or 1 (and 1 needs num_critics >= 2), got {self.ucb_std_ddof}")


class AgentState(flax.struct.PyTreeNode):
    """Everything an update changes: networks, optimiser states, target critics, step count."""

    actor: TrainState
    critic: TrainState
    target_critic_params: Any
    temperature: TrainState
    step: jax.Array
    observation_dim: int = flax.struct.field(pytree_node=False, default=0)
    action_dim: int = flax.struct.field(pytree_node=False, default=0)
    observation_stats: dict | None = None
    """{"mean", "std"}: (obs,) of ``normalize_observations``, None without it. Held by the state
    (saved with it, kept by the switch: the networks learned on that scaling), so acting needs
    no config."""


def _restore_state(target: AgentState, saved: dict) -> AgentState:
    """Checkpoint restore of an :class:`AgentState`, for files written before
    ``observation_stats`` existed too (read as None: unnormalised). The statistics come from the
    file, not the template, so a state saved beside an unprepared config keeps them."""
    names = [f.name for f in dataclasses.fields(AgentState) if f.metadata.get("pytree_node", True)]
    missing = [n for n in names if n not in saved and n != "observation_stats"]
    if missing or set(saved) - set(names):
        raise ValueError(f"checkpoint state has fields {sorted(saved)}, expected {names}")
    restored = {
        n: flax.serialization.from_state_dict(getattr(target, n), saved[n], name=n)
        for n in names
        if n != "observation_stats"
    }
    stats = saved.get("observation_stats")
    restored["observation_stats"] = (
        None if stats is None else {k: jnp.asarray(v, jnp.float32) for k, v in stats.items()}
    )
    return target.replace(**restored)


flax.serialization.register_serialization_state(
    AgentState,
    lambda state: {
        f.name: flax.serialization.to_state_dict(getattr(state, f.name))
        for f in dataclasses.fields(AgentState)
        if f.metadata.get("pytree_node", True)
    },
    _restore_state,
    override=True,
)


def networks(config: SACNConfig, action_dim: int) -> tuple[TanhGaussianActor, EnsembleCritic, Temperature]:
    actor = TanhGaussianActor(action_dim, config.hidden_dims, config.dtype)
    critic = EnsembleCritic(config.num_critics, critic_hidden_dims(config), config.dtype)
    return actor, critic, Temperature(config.initial_temperature)


def critic_hidden_dims(config: SACNConfig) -> tuple[int, ...]:
    """The critics' hidden widths: ``hidden_dims``, or ``critic_hidden_layers`` × ``hidden_dims[0]``."""
    if config.critic_hidden_layers is None:
        return tuple(config.hidden_dims)
    return (config.hidden_dims[0],) * config.critic_hidden_layers


def observation_stats(config: SACNConfig) -> dict | None:
    """{"mean": μ, "std": σ} when ``normalize_observations`` and :func:`prepare` has set them."""
    if not config.normalize_observations or config.observation_mean is None:
        return None
    return {
        "mean": jnp.asarray(config.observation_mean, jnp.float32),
        "std": jnp.asarray(config.observation_std, jnp.float32),
    }


def normalize(state: AgentState, observations: jax.Array) -> jax.Array:
    """(s − μ)/σ with the state's statistics; s itself without them. (..., obs)."""
    if state.observation_stats is None:
        return observations
    return (observations - state.observation_stats["mean"]) / state.observation_stats["std"]


def create_agent(key: jax.Array, observation_dim: int, action_dim: int, config: SACNConfig) -> AgentState:
    """Fresh networks and optimisers; target critics start equal to the critics."""
    config.validate()
    actor, critic, temperature = networks(config, action_dim)
    k_actor, k_critic, k_temp = jax.random.split(key, 3)
    obs = jnp.zeros((1, observation_dim), jnp.float32)
    act = jnp.zeros((1, action_dim), jnp.float32)
    actor_params = actor.init(k_actor, obs)
    critic_params = critic.init(k_critic, obs, act)
    temp_params = temperature.init(k_temp)
    return AgentState(
        actor=TrainState.create(apply_fn=actor.apply, params=actor_params, tx=optax.adam(config.actor_lr)),
        critic=TrainState.create(apply_fn=critic.apply, params=critic_params, tx=optax.adam(config.critic_lr)),
        target_critic_params=critic_params,
        temperature=TrainState.create(
            apply_fn=temperature.apply, params=temp_params, tx=optax.adam(config.temperature_lr)
        ),
        step=jnp.zeros((), jnp.int32),
        observation_dim=observation_dim,
        action_dim=action_dim,
        observation_stats=observation_stats(config),
    )


# ---------------------------------------------------------------------------------------------
# Losses: module-level pure functions with explicit arguments.


def td_loss(q_pred: jax.Array, target: jax.Array, weights: jax.Array, masks: jax.Array | None = None) -> jax.Array:
    """Σ_i mean_b m_ib w_b (Q_i(s_b, a_b) − y_b)², m = bootstrap masks (all ones without them;
    the mean over the whole batch, as SUNRISE's code). q_pred: (N, B); target, weights: (B,);
    masks: (B, N) or None -> ()."""
    w = weights[None, :] if masks is None else weights[None, :] * masks.T  # (1 or N, B)
    return jnp.sum(jnp.mean(w * (q_pred - target[None, :]) ** 2, axis=1))


def conservative_penalty(
    q_data: jax.Array,
    q_uniform: jax.Array,
    q_policy: jax.Array,
    logp_policy: jax.Array,
    q_next_policy: jax.Array,
    logp_next_policy: jax.Array,
    action_dim: int,
) -> jax.Array:
    """CQL's penalty per member, before the factor β:
    mean_b[ logsumexp_k {Q(s, u_k) − log 0.5^|A|, Q(s, a_k) − log π(a_k|s), Q(s, a'_k) − log π(a'_k|s')}
            − Q(s, a) ].

    q_data: (N, B); q_uniform, q_policy, q_next_policy: (N, n, B); logp_*: (n, B),
    already stop-gradient. Returns (N,).
    """
    uniform_log_density = action_dim * math.log(0.5)
    stacked = jnp.concatenate(
        [q_uniform - uniform_log_density, q_policy - logp_policy[None], q_next_policy - logp_next_policy[None]], axis=1
    )  # (N, 3n, B)
    return jnp.mean(jax.nn.logsumexp(stacked, axis=1) - q_data, axis=1)


def calibrate(q: jax.Array, returns_to_go: jax.Array) -> jax.Array:
    """Cal-QL's lower bound: max(Q(s, a_k), G(s, a)) with G the Monte-Carlo return-to-go of the
    data transition. q: (N, n, B); returns_to_go: (B,) -> (N, n, B)."""
    return jnp.maximum(q, returns_to_go[None, None, :])


def reduce_penalty(penalty: jax.Array, reduction: str) -> jax.Array:
    """CQL's penalty over members, (N,) -> (): mean (the reference code, d3rlpy 1.x's
    ``logsumexp.mean(dim=0).mean() - data_values.mean(dim=0).mean()``) or sum."""
    return jnp.mean(penalty) if reduction == "mean" else jnp.sum(penalty)


def actor_loss(q: jax.Array, log_prob: jax.Array, alpha: jax.Array, reduction: str) -> jax.Array:
    """mean_b[α log π(a|s) − reduce_i Q_i(s, a)]. q: (N, B); log_prob: (B,) -> ()."""
    q_reduced = jnp.min(q, axis=0) if reduction == "min" else jnp.mean(q, axis=0)
    return jnp.mean(alpha * log_prob - q_reduced)


def temperature_loss(alpha: jax.Array, log_prob: jax.Array, target_entropy: float) -> jax.Array:
    """α · mean_b[−log π(a|s) − H̄]: α grows while the entropy is below its target."""
    return alpha * jnp.mean(-jax.lax.stop_gradient(log_prob) - target_entropy)


def log_temperature_loss(log_alpha: jax.Array, log_prob: jax.Array, target_entropy: float) -> jax.Array:
    """log α · mean_b[−log π(a|s) − H̄], CORL's ``−(log α · (log π + H̄)).mean()``: the gradient on
    log α is the entropy gap itself, where :func:`temperature_loss`'s is α times it."""
    return log_alpha * jnp.mean(-jax.lax.stop_gradient(log_prob) - target_entropy)


def temperature_objective(
    apply_fn: Callable, params: Any, log_prob: jax.Array, target_entropy: float, form: str
) -> jax.Array:
    """The loss of the ``Temperature`` parameters ``params`` in ``form`` (``temperature_loss_form``):
    :func:`temperature_loss` ("alpha") or :func:`log_temperature_loss` ("log_alpha"). BR's
    ensemble α uses it too."""
    if form == "log_alpha":
        return log_temperature_loss(params["params"]["log_alpha"], log_prob, target_entropy)
    return temperature_loss(apply_fn(params), log_prob, target_entropy)


# ---------------------------------------------------------------------------------------------
# The update.


def update(state: AgentState, batch: Batch, key: jax.Array, config: SACNConfig) -> tuple[AgentState, dict]:
    """One gradient step of temperature, critics and actor (``temperature_order`` says whether α
    steps first or last), then the soft target update."""
    k_next, k_rule, k_cql, k_actor = jax.random.split(key, 4)
    target_entropy = -float(state.action_dim) if config.target_entropy is None else config.target_entropy
    if state.observation_stats is not None:
        batch = {
            **batch,
            "observations": normalize(state, batch["observations"]),
            "next_observations": normalize(state, batch["next_observations"]),
        }
    obs = batch["observations"]
    form = config.temperature_loss_form
    if config.temperature_order == "first":
        mean, log_std = state.actor.apply_fn(state.actor.params, obs)
        _, fresh_log_prob = tanh_gaussian_sample(jax.random.fold_in(key, 4), mean, log_std)  # (B,)
        temperature, t_loss = _temperature_step(state.temperature, fresh_log_prob, target_entropy, form)
        alpha = temperature.apply_fn(temperature.params)
    else:
        alpha = state.temperature.apply_fn(state.temperature.params)
    y, weights = bellman_target(state, batch, (k_next, k_rule), alpha, config)  # (B,), (B,)
    critic, (td, penalty, q_pred) = _critic_step(state, batch, y, weights, k_cql, config)
    actor_reads = critic if config.actor_q_params == "updated" else state.critic
    actor, (a_loss, log_prob) = _actor_step(state, actor_reads, obs, alpha, k_actor, config)
    if config.temperature_order == "last":
        temperature, t_loss = _temperature_step(state.temperature, log_prob, target_entropy, form)
    new_state = state.replace(
        actor=actor,
        critic=critic,
        temperature=temperature,
        step=state.step + 1,
        target_critic_params=soft_update(critic.params, state.target_critic_params, config.tau),
    )
    info = {
        "critic_loss": td,
        "conservative_penalty": penalty,
        "actor_loss": a_loss,
        "temperature_loss": t_loss,
        "temperature": alpha,
        "entropy": -jnp.mean(log_prob),
        "q_pred": jnp.mean(q_pred),
        "target_q": jnp.mean(y),
        **exploration.sunrise_weight_stats(weights),
        "finite": all_finite(td, penalty, a_loss, t_loss, critic.params, actor.params, temperature.params),
    }
    return new_state, info


def _temperature_step(temperature: TrainState, log_prob: jax.Array, target_entropy: float, form: str = "alpha"):
    """log α's gradient step on :func:`temperature_loss` (``form="alpha"``) or
    :func:`log_temperature_loss` (``"log_alpha"``); log_prob: (B,). Returns (state, loss)."""
    t_loss, grads = jax.value_and_grad(
        lambda p: temperature_objective(temperature.apply_fn, p, log_prob, target_entropy, form)
    )(temperature.params)
    return temperature.apply_gradients(grads=grads), t_loss


def bellman_target(
    state: AgentState, batch: Batch, keys: tuple[jax.Array, jax.Array], alpha: jax.Array, config: SACNConfig
) -> tuple[jax.Array, jax.Array]:
    """y = r + γ(1 − d) V(s') and SUNRISE's weights, both (B,), stop-gradient. V(s') is the target
    rule over the target critics at a' ~ π(·|s') minus α log π(a'|s') (``backup="soft"``), without
    that entropy term (``"sampled"``), at a' = tanh μ(s') (``"deterministic"``), or the max over n
    samples a'_k ~ π(·|s') of the rule (``"max"``: CQL's max backup, which Cal-QL's own code uses).
    ``keys``: the next actions' and the target rule's; the SUNRISE ``batch`` weight's fresh draws
    use ``fold_in(keys[0], 1)``."""
    k_next, k_rule = keys
    next_obs = batch["next_observations"]
    batch_size, action_dim = batch["actions"].shape
    next_mean, next_log_std = state.actor.apply_fn(state.actor.params, next_obs)
    rule = targets.get_target_rule(config.target_rule)
    if config.backup == "max":
        n_max = config.cql_num_samples
        shape = (n_max, *next_mean.shape)
        next_actions, _ = tanh_gaussian_sample(
            k_next, jnp.broadcast_to(next_mean, shape), jnp.broadcast_to(next_log_std, shape)
        )
        obs_n = jnp.broadcast_to(next_obs, (n_max, *next_obs.shape)).reshape(-1, next_obs.shape[-1])
        q_samples = state.critic.apply_fn(
            state.target_critic_params, obs_n, next_actions.reshape(-1, action_dim)
        )  # (N, n B)
        values = jnp.max(rule(q_samples, k_rule).reshape(n_max, batch_size), axis=0)  # (B,)
        q_next = q_samples[:, :batch_size]  # (N, B), for the (disabled) SUNRISE weight's shape
    elif config.backup == "deterministic":
        q_next = state.critic.apply_fn(state.target_critic_params, next_obs, deterministic_action(next_mean))  # (N, B)
        values = rule(q_next, k_rule)  # (B,)
    else:
        next_actions, next_log_prob = tanh_gaussian_sample(k_next, next_mean, next_log_std)
        q_next = state.critic.apply_fn(state.target_critic_params, next_obs, next_actions)  # (N, B)
        values = rule(q_next, k_rule)  # (B,)
        if config.backup == "soft":
            values = values - alpha * next_log_prob
    y = jax.lax.stop_gradient(batch["rewards"] + config.discount * (1.0 - batch["terminals"]) * values)
    q_draws = None
    if config.sunrise_weighting == "batch" and config.sunrise_batch_samples != 0:
        draws = config.sunrise_batch_samples or config.num_critics
        q_draws = _target_values_of_draws(
            state, next_obs, (next_mean, next_log_std), jax.random.fold_in(k_next, 1), draws
        )
    return y, exploration.sunrise_weights(q_next, config.sunrise_temperature, config.sunrise_weighting, q_draws)


def _target_values_of_draws(
    state: AgentState, next_obs: jax.Array, policy: tuple[jax.Array, jax.Array], key: jax.Array, draws: int
) -> jax.Array:
    """The target critics at ``draws`` fresh actions a'_j ~ π(·|s') (the reference code's SUNRISE
    batch weight, one ``self._policy.sample`` per member): (draws, N, B)."""
    mean, log_std = policy
    shape = (draws, *mean.shape)
    actions, _ = tanh_gaussian_sample(
        key, jnp.broadcast_to(mean, shape), jnp.broadcast_to(log_std, shape)
    )  # (K, B, act)
    obs = jnp.broadcast_to(next_obs, (draws, *next_obs.shape)).reshape(-1, next_obs.shape[-1])
    q = state.critic.apply_fn(state.target_critic_params, obs, actions.reshape(-1, mean.shape[-1]))  # (N, K B)
    return jnp.swapaxes(q.reshape(q.shape[0], draws, mean.shape[0]), 0, 1)  # (K, N, B)


def _penalty_actions(state: AgentState, batch: Batch, key: jax.Array, n: int):
    """CQL's sampled actions for the penalty: n uniform, n from π(·|s), n from π(·|s'), all
    stop-gradient, stacked after the dataset actions for one critic pass. Returns the
    ((3n + 1) B, obs) observations, ((3n + 1) B, act) actions and the (n, B) log-probs of the
    policy's two sets."""
    obs, actions = batch["observations"], batch["actions"]
    batch_size, action_dim = actions.shape
    k_uniform, k_pi, k_pi_next = jax.random.split(key, 3)
    uniform = jax.random.uniform(k_uniform, (n, batch_size, action_dim), minval=-1.0, maxval=1.0)
    pis = []
    for k, o in ((k_pi, obs), (k_pi_next, batch["next_observations"])):
        mean, log_std = state.actor.apply_fn(state.actor.params, o)
        pis.append(
            tanh_gaussian_sample(
                k, jnp.broadcast_to(mean, (n, *mean.shape)), jnp.broadcast_to(log_std, (n, *log_std.shape))
            )
        )  # (n, B, act), (n, B)
    (pi_actions, pi_log_prob), (pi_next_actions, pi_next_log_prob) = pis
    sampled = jnp.concatenate([uniform, pi_actions, pi_next_actions], axis=0)  # (3n, B, act)
    all_obs = jnp.broadcast_to(obs, (3 * n + 1, *obs.shape)).reshape(-1, obs.shape[-1])
    all_actions = jnp.concatenate([actions[None], sampled], axis=0).reshape(-1, action_dim)
    return jax.lax.stop_gradient((all_obs, all_actions, pi_log_prob, pi_next_log_prob))


def _critic_step(state: AgentState, batch: Batch, y: jax.Array, weights: jax.Array, key: jax.Array, config: SACNConfig):
    """The critics' gradient step on TD loss + β · reduce_i(penalty_i) (β = 0: SAC-N)."""
    conservative, n = config.conservative_weight > 0, config.cql_num_samples
    batch_size, action_dim = batch["actions"].shape
    if conservative:
        all_obs, all_actions, pi_log_prob, pi_next_log_prob = _penalty_actions(state, batch, key, n)

    def loss_fn(critic_params):
        if conservative:
            q_all = state.critic.apply_fn(critic_params, all_obs, all_actions)  # (N, (3n+1) B)
            q_all = q_all.reshape(config.num_critics, 3 * n + 1, batch_size)  # (N, 3n+1, B)
            q_pred = q_all[:, 0]  # (N, B)
            q_policy, q_next_policy = q_all[:, n + 1 : 2 * n + 1], q_all[:, 2 * n + 1 :]  # (N, n, B) each
            if config.cql_lower_bound == "returns_to_go":  # Cal-QL: max(Q, G) for the policy's actions
                q_policy, q_next_policy = (
                    calibrate(q_policy, batch["returns_to_go"]),
                    calibrate(q_next_policy, batch["returns_to_go"]),
                )
            penalty = conservative_penalty(
                q_pred,
                q_all[:, 1 : n + 1],
                q_policy,
                pi_log_prob,
                q_next_policy,
                pi_next_log_prob,
                action_dim,
            )  # (N,)
        else:
            q_pred = state.critic.apply_fn(critic_params, batch["observations"], batch["actions"])  # (N, B)
            penalty = jnp.zeros((config.num_critics,))
        td = td_loss(q_pred, y, weights, batch.get("masks"))
        loss = td + config.conservative_weight * reduce_penalty(penalty, config.conservative_reduction)
        return loss, (td, jnp.mean(penalty), q_pred)

    (_, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.critic.params)
    return state.critic.apply_gradients(grads=grads), aux


def _actor_step(
    state: AgentState, critic: TrainState, obs: jax.Array, alpha: jax.Array, key: jax.Array, config: SACNConfig
):
    """The actor's gradient step, against the updated critics."""

    def loss_fn(actor_params):
        mean, log_std = state.actor.apply_fn(actor_params, obs)
        new_actions, log_prob = tanh_gaussian_sample(key, mean, log_std)
        q = critic.apply_fn(critic.params, obs, new_actions)  # (N, B)
        return actor_loss(q, log_prob, alpha, config.actor_q_reduction), log_prob

    (a_loss, log_prob), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.actor.params)
    return state.actor.apply_gradients(grads=grads), (a_loss, log_prob)


update_jit = jax.jit(update, static_argnames="config")


# ---------------------------------------------------------------------------------------------
# Acting.


@jax.jit
def eval_action(state: AgentState, observation: jax.Array) -> jax.Array:
    """Deterministic evaluation action tanh(μ(s)); observation (obs,) or (B, obs)."""
    mean, _ = state.actor.apply_fn(state.actor.params, normalize(state, observation))
    return deterministic_action(mean)


@jax.jit
def sample_action(state: AgentState, observation: jax.Array, key: jax.Array) -> jax.Array:
    """a ~ π(·|s)."""
    mean, log_std = state.actor.apply_fn(state.actor.params, normalize(state, observation))
    return tanh_gaussian_sample(key, mean, log_std)[0]


def _explore(state: AgentState, observation: jax.Array, key: jax.Array, head: jax.Array, config: SACNConfig):
    k = config.num_candidates or config.num_critics
    if config.exploration != "none":
        observation = normalize(state, observation)  # sample_action normalises its own
    if config.exploration == "ucb":
        return exploration.ucb_action(
            state.actor, state.critic, observation, key, k, float(config.ucb_lambda), int(config.ucb_std_ddof)
        )
    if config.exploration == "bootstrapped-dqn":
        return exploration.head_action(state.actor, state.critic, observation, key, k, head)
    if config.exploration == "oac":
        return exploration.oac_action(
            state.actor, state.critic, observation, key, float(config.oac_beta_ub), float(config.oac_delta)
        )
    return sample_action(state, observation, key)


_explore_jit = jax.jit(_explore, static_argnames="config")


def explore_action(
    state: AgentState, observation: np.ndarray, key: jax.Array, config: SACNConfig, head: int = 0
) -> np.ndarray:
    """The data-collecting action the config asks for (``exploration``); ``head`` is the member
    Bootstrapped DQN follows in this episode. observation (obs,) -> (act,)."""
    return np.asarray(_explore_jit(state, jnp.asarray(observation, jnp.float32), key, jnp.asarray(head), config))


# ---------------------------------------------------------------------------------------------
# Diagnostics, the switch, and the learner record the loops speak to.


@jax.jit
def diagnostics(state: AgentState, batch: Batch) -> dict:
    """Paper Fig. 1b/1c quantities on a batch of dataset transitions: mean Q(s, a_data),
    ensemble standard deviation, and the mean L2 distance between π's deterministic action
    and the dataset action."""
    obs, actions = normalize(state, batch["observations"]), batch["actions"]
    q = state.critic.apply_fn(state.critic.params, obs, actions)  # (N, B)
    mean, _ = state.actor.apply_fn(state.actor.params, obs)
    return ensemble_diagnostics(q, deterministic_action(mean), actions)


def switch_to_online(state: AgentState, online: SACNConfig, optimizers: str = "restore") -> AgentState:
    """Algorithm 1's switch (docs/algorithms.md, "The switch"): keep actor, critics, target
    critics and temperature; the online learner's config then drops the conservative term and
    sets the backup, the target rule and the exploration.

    ``optimizers="restore"`` keeps the pre-trained Adam states (moments and step counts), as the
    reference code does (d3rlpy's ``load_model``); ``"reset"`` starts them fresh. Either way the
    online config's learning rates apply from here on. The observation statistics (or their
    absence) are the pre-trained state's: the networks learned on that scaling.
    """
    return keep_networks(create_agent, state, online, optimizers)


def prepare(config: SACNConfig, dataset: Any) -> SACNConfig:
    """The data-dependent settings: with ``normalize_observations``, the dataset's per-feature
    mean and std + 10⁻³ of its observations (CORL's ``compute_mean_std(..., eps=1e-3)``)."""
    if not config.normalize_observations:
        return config
    if dataset is None:
        if config.observation_mean is not None:
            return config
        raise ValueError("normalize_observations needs the offline dataset's statistics")
    observations = np.asarray(dataset.observations, np.float64)
    return dataclasses.replace(
        config,
        observation_mean=tuple(float(x) for x in observations.mean(0)),
        observation_std=tuple(float(x) + 1e-3 for x in observations.std(0)),
    )


def dataset_arrays(config: SACNConfig, dataset: Any) -> dict[str, np.ndarray]:
    """The dataset's transitions, with Cal-QL's ``returns_to_go`` computed along the dataset's own
    episodes when ``cql_lower_bound`` asks for it (docs/algorithms.md, "Cal-QL")."""
    arrays = dataset.transitions()
    if config.cql_lower_bound == "returns_to_go":
        arrays["returns_to_go"] = returns_to_go(
            dataset.rewards, dataset.terminals, dataset.episode_ids, config.discount
        )
    return arrays


def make_replay(
    config: SACNConfig,
    run: replays.BufferSettings,
    observation_dim: int,
    action_dim: int,
    arrays: dict | None,
    rng: np.random.Generator,
    saved: dict | None = None,
) -> replays.Replay:
    """The uniform replay, with SUNRISE's bootstrap masks (``bootstrap_masks``) and, for Cal-QL,
    whole episodes stored with their returns-to-go."""
    return replays.uniform_replay(
        config,
        run,
        observation_dim,
        action_dim,
        arrays,
        rng,
        saved,
        num_masks=config.num_critics if config.bootstrap_masks else 0,
        episode_discount=config.discount if config.cql_lower_bound == "returns_to_go" else None,
    )


LEARNER = Learner(
    name="sacn",
    config_type=SACNConfig,
    state_type=AgentState,
    create=create_agent,
    update=update,
    eval_action=eval_action,
    explore=_explore,
    diagnostics=diagnostics,
    switch=switch_to_online,
    dataset_arrays=dataset_arrays,
    make_replay=make_replay,
    prepare=prepare,
)
