"""Uncertainty-driven pieces of SUNRISE, Bootstrapped DQN and OAC (docs/algorithms.md,
"Exploration"): weighted Bellman backups, bootstrap masks, and the exploring actions (UCB, a
head's greedy candidate, OAC's shifted Gaussian). Pure functions with explicit arguments.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax.training.train_state import TrainState

from enoto.choices import SUNRISE_WEIGHTINGS
from enoto.ensemble.networks import tanh_gaussian_sample


def sunrise_weights(q_next: jax.Array, temperature: float, mode: str, q_draws: jax.Array | None = None) -> jax.Array:
    """Weights of the TD errors, ``w = sigmoid(−std · T_w) + 0.5`` ∈ (0.5, 1], stop-gradient.

    q_next: (N, B), target critics at (s', a'), a' the backup's next action. Returns (B,).
    The std is the population std (ddof = 0), as the reference code's ``np.std``.
    - ``sample`` (default, SUNRISE as the paper describes it): std over members per transition.
    - ``batch`` (the reference code, E2O's ``E2OImpl.update_critic``): one scalar for the whole
      batch, ``mean_j std_i mean_b Q̄_i(s'_b, a'_jb)``: for each of K draws a'_j the std across
      members of each member's batch-mean target value, averaged over the draws. ``q_draws``
      (K, N, B) holds the target critics at those draws (the reference code: K = N fresh
      samples of π(·|s')); without it the one draw is the backup's a' (``q_next``).
    - ``none``: all ones.
    """
    q_next = jax.lax.stop_gradient(q_next)
    if mode == "none":
        return jnp.ones(q_next.shape[1:], q_next.dtype)
    if mode == "sample":
        std = jnp.std(q_next, axis=0)  # (B,)
    elif mode == "batch":
        draws = q_next[None] if q_draws is None else jax.lax.stop_gradient(q_draws)  # (K, N, B)
        std = jnp.broadcast_to(jnp.mean(jnp.std(jnp.mean(draws, axis=2), axis=1)), q_next.shape[1:])  # (B,)
    else:
        raise ValueError(f"unknown sunrise weighting {mode!r}; expected one of {SUNRISE_WEIGHTINGS}")
    return jax.nn.sigmoid(-std * temperature) + 0.5


SUNRISE_LOW_WEIGHT = 0.6
"""The weight below which :func:`sunrise_weight_stats` counts a transition as down-weighted."""


def sunrise_weight_stats(weights: jax.Array) -> dict[str, jax.Array]:
    """The diagnostics of one batch's SUNRISE weights (B,): their mean, std, and the share below
    :data:`SUNRISE_LOW_WEIGHT`. A weight that barely varies over the batch is a constant factor on
    the TD loss, which Adam's normalisation cancels: the std and the low share say whether the
    weighting does anything at a run's scale of ensemble disagreement."""
    return {
        "sunrise_weight": jnp.mean(weights),
        "sunrise_weight_std": jnp.std(weights),
        "sunrise_weight_low": jnp.mean((weights < SUNRISE_LOW_WEIGHT).astype(jnp.float32)),
    }


def ucb_scores(q: jax.Array, ucb_lambda: float, ddof: int = 1) -> jax.Array:
    """UCB score mean_i Q_i + λ std_i Q_i, the std with ``ddof`` (1: the reference's
    ``torch.std``, the sample std). q: (N, K) -> (K,)."""
    return jnp.mean(q, axis=0) + ucb_lambda * jnp.std(q, axis=0, ddof=ddof)


def ucb_select(candidates: jax.Array, q: jax.Array, ucb_lambda: float, ddof: int = 1) -> jax.Array:
    """The candidate with the highest UCB score. candidates: (K, act), q: (N, K) -> (act,)."""
    return candidates[jnp.argmax(ucb_scores(q, ucb_lambda, ddof))]


def head_select(candidates: jax.Array, q: jax.Array, head: jax.Array) -> jax.Array:
    """Bootstrapped DQN adapted to continuous actions: the candidate that member ``head`` rates
    highest. candidates: (K, act), q: (N, K), head: () int -> (act,)."""
    return candidates[jnp.argmax(q[head])]


def bootstrap_masks(rng: np.random.Generator, batch: int, num_members: int, probability: float = 0.5) -> np.ndarray:
    """SUNRISE's bootstrap masks, drawn on the host when transitions are stored: Bernoulli(p) per
    transition and member, at least one member on per transition (an all-off row gets one member
    chosen uniformly). Returns (B, N) float32."""
    masks = rng.random((batch, num_members)) < probability
    empty = ~masks.any(axis=1)
    masks[np.flatnonzero(empty), rng.integers(0, num_members, int(empty.sum()))] = True
    return masks.astype(np.float32)


def oac_shift(mean: jax.Array, log_std: jax.Array, grad: jax.Array, delta: float) -> jax.Array:
    """OAC's optimistic shift of the pre-tanh mean: μ_E = μ + √(2δ) · Σ g / ‖g‖_Σ with
    Σ = diag(σ²) and ‖g‖_Σ = √(gᵀ Σ g); g = ∇_u Q_UB(s, tanh u) at u = μ. Shapes (..., act)."""
    var = jnp.exp(2.0 * log_std)
    norm = jnp.sqrt(jnp.sum(var * grad**2, axis=-1, keepdims=True))
    return mean + jnp.sqrt(2.0 * delta) * var * grad / jnp.maximum(norm, 1e-8)


# ---------------------------------------------------------------------------------------------
# Exploring actions of a tanh-Gaussian actor and an ensemble critic (their TrainStates).


@functools.partial(jax.jit, static_argnames=("num_candidates", "ucb_lambda", "ddof"))
def ucb_action(
    actor: TrainState,
    critic: TrainState,
    observation: jax.Array,
    key: jax.Array,
    num_candidates: int,
    ucb_lambda: float,
    ddof: int = 1,
) -> jax.Array:
    """SUNRISE's UCB: draw K candidates from π(·|s), act with argmax of mean + λ·std over members
    (std with ``ddof``, 1 as the reference's ``torch.std``). observation: (obs,) -> (act,)."""
    candidates, q = _candidates(actor, critic, observation, key, num_candidates)
    return ucb_select(candidates, q, ucb_lambda, ddof)


@functools.partial(jax.jit, static_argnames="num_candidates")
def head_action(
    actor: TrainState, critic: TrainState, observation: jax.Array, key: jax.Array, num_candidates: int, head: jax.Array
) -> jax.Array:
    """Bootstrapped DQN: K candidates from π(·|s), act with argmax_a Q_head(s, a). (obs,) -> (act,)."""
    return head_select(*_candidates(actor, critic, observation, key, num_candidates), head)


def _candidates(
    actor: TrainState, critic: TrainState, observation: jax.Array, key: jax.Array, num: int
) -> tuple[jax.Array, jax.Array]:
    """K actions drawn from π(·|s) and every member's value of them: (K, act), (N, K)."""
    mean, log_std = actor.apply_fn(actor.params, observation)
    shape = (num, mean.shape[-1])
    candidates, _ = tanh_gaussian_sample(key, jnp.broadcast_to(mean, shape), jnp.broadcast_to(log_std, shape))
    obs = jnp.broadcast_to(observation, (num, observation.shape[-1]))
    return candidates, critic.apply_fn(critic.params, obs, candidates)


@functools.partial(jax.jit, static_argnames=("beta_ub", "delta"))
def oac_action(
    actor: TrainState, critic: TrainState, observation: jax.Array, key: jax.Array, beta_ub: float, delta: float
) -> jax.Array:
    """OAC: shift π's pre-tanh mean along ∇_u Q_UB(s, tanh u) (:func:`oac_shift`), then sample
    from N(μ_E, Σ) and squash. (obs,) -> (act,)."""
    mean, log_std = actor.apply_fn(actor.params, observation)

    def q_upper(u):
        q = critic.apply_fn(critic.params, observation[None], jnp.tanh(u)[None])[:, 0]  # (N,)
        return jnp.mean(q) + beta_ub * jnp.std(q)

    shifted = oac_shift(mean, log_std, jax.grad(q_upper)(mean), delta)
    return tanh_gaussian_sample(key, shifted, log_std)[0]
