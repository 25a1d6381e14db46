"""Ensemble target rules T({Q̄_i(s', a')}_i) (docs/algorithms.md, "Target rules").

Every rule is a pure function ``rule(q, key) -> (batch,)`` taking the target critics' values
``q`` of shape (N, batch) and a PRNG key (ignored by the deterministic rules). Random rules draw
their randomness once per call, i.e. once per update, shared by the whole batch, as the
reference code and REDQ do.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from enoto.choices import TARGET_RULE_NAMES

TargetRule = Callable[[jax.Array, jax.Array], jax.Array]


def min_q(q: jax.Array, key: jax.Array | None = None) -> jax.Array:
    """MinQ: ``T = min_i q_i``. q: (N, B) -> (B,)."""
    del key
    return jnp.min(q, axis=0)


def mean_q(q: jax.Array, key: jax.Array | None = None) -> jax.Array:
    """MeanQ: ``T = (1/N) Σ_i q_i``. q: (N, B) -> (B,)."""
    del key
    return jnp.mean(q, axis=0)


def rem(q: jax.Array, key: jax.Array) -> jax.Array:
    """REM: ``T = Σ_i κ_i q_i`` with κ ~ Uniform(0, 1)^N normalised to sum to 1.

    κ is drawn once per call (per update). q: (N, B) -> (B,).
    """
    kappa = jax.random.uniform(key, (q.shape[0],), dtype=q.dtype)  # (N,)
    kappa = kappa / jnp.sum(kappa)
    return jnp.einsum("n,nb->b", kappa, q)


def random_min_pair(q: jax.Array, key: jax.Array) -> jax.Array:
    """RandomMinPair (REDQ with M = 2): min over two distinct members drawn once per call.

    q: (N, B) -> (B,).
    """
    _require_pairs(q, "random_min_pair")
    pair = jax.random.choice(key, q.shape[0], (2,), replace=False)  # (2,)
    return jnp.min(q[pair], axis=0)


def weighted_min_pair(q: jax.Array, key: jax.Array | None = None) -> jax.Array:
    """WeightedMinPair: mean over all N(N−1)/2 pairs i<j of min(q_i, q_j).

    Closed form (the expectation of RandomMinPair): with q sorted ascending along members,
    q_(1) ≤ … ≤ q_(N), the k-th smallest value is the minimum of exactly (N − k) pairs, so
    ``WMP = Σ_k (N − k) q_(k) / (N(N−1)/2)``. O(N log N) instead of the reference code's
    loop over the pairs. q: (N, B) -> (B,).
    """
    del key
    _require_pairs(q, "weighted_min_pair")
    n = q.shape[0]
    q_sorted = jnp.sort(q, axis=0)  # (N, B), ascending
    weights = jnp.arange(n - 1, -1, -1, dtype=q.dtype) / (n * (n - 1) / 2)  # (N,): N−k for k=1..N
    return jnp.einsum("n,nb->b", weights, q_sorted)


def _require_pairs(q: jax.Array, name: str) -> None:
    if q.shape[0] < 2:
        raise ValueError(f"target rule {name!r} needs at least 2 critics, got num_critics={q.shape[0]}")


TARGET_RULES: dict[str, TargetRule] = {
    "min": min_q,
    "mean": mean_q,
    "rem": rem,
    "random_min_pair": random_min_pair,
    "weighted_min_pair": weighted_min_pair,
}
"""Names accepted by ``target_rule`` in every agent config."""

assert tuple(TARGET_RULES) == TARGET_RULE_NAMES  # enoto/choices.py holds the one list

NEEDS_PAIRS = frozenset({"random_min_pair", "weighted_min_pair"})


def get_target_rule(name: str) -> TargetRule:
    try:
        return TARGET_RULES[name]
    except KeyError:
        raise ValueError(f"unknown target rule {name!r}; expected one of {sorted(TARGET_RULES)}") from None
