"""Update-throughput benchmark on synthetic data (``enoto bench``)."""

from __future__ import annotations

import time
import types
from typing import Any, cast

import jax
import jax.numpy as jnp
import numpy as np

from enoto.agents import learner as learners
from enoto.choices import BENCH_ALGOS
from enoto.data.dataset import Dataset
from enoto.run import methods

BENCH_CONFIGS: dict[str, tuple[str, dict[str, Any]]] = {
    "cql-n": ("sacn", dict(methods.CQL)),  # CQL as the methods run it
    "sac-n": ("sacn", dict(target_rule="weighted_min_pair", sunrise_weighting="sample")),
    "calql": ("sacn", {**methods.CAL_QL, "cql_lower_bound": "none"}),
    "iql": ("iql", {}),
    "awac": ("awac", {}),
    "lapo-n": ("lapo", dict(normalize=False, reward_normalization="none", losses="main")),  # the offline update
}
"""``enoto bench --algo`` -> (the learner, found through the registry, and its settings)."""


def bench_config(algo: str, num_critics: int, batch_size: int, hidden_dims, compute_dtype: str) -> Any:
    """sac-n: WeightedMinPair (min for N = 1) + per-sample SUNRISE; cql-n: CQL-N (β = 5, n = 10);
    calql: Cal-QL's losses (``enoto.run.methods.CAL_QL``) without the returns-to-go bound; iql, awac,
    lapo-n: their learners' defaults. N, batch size, layers and dtype are the arguments' for every
    learner (so not each method's own: IQL and Cal-QL run N = 2, AWAC a batch of 1024, LAPO 512),
    and synthetic data needs none of the dataset-dependent reward scalings and z-scoring."""
    if algo not in BENCH_CONFIGS:
        raise ValueError(f"unknown algo {algo!r}; expected one of {', '.join(BENCH_ALGOS)}")
    learner, settings = BENCH_CONFIGS[algo]
    settings = {
        **settings,
        "num_critics": num_critics,
        "batch_size": batch_size,
        "hidden_dims": tuple(hidden_dims),
        "compute_dtype": compute_dtype,
    }
    if settings.get("target_rule") == "weighted_min_pair" and num_critics < 2:
        settings["target_rule"] = "min"
    return learners.get(learner).config_type(**settings)


def synthetic_data(size: int, observation_dim: int, action_dim: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "observations": rng.normal(size=(size, observation_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (size, action_dim)).astype(np.float32),
        "rewards": rng.normal(size=size).astype(np.float32),
        "next_observations": rng.normal(size=(size, observation_dim)).astype(np.float32),
        "terminals": (rng.uniform(size=size) < 0.01).astype(np.float32),
    }


def learner_batch(size: int, obs: int, act: int, seed: int, other_seed: int) -> dict[str, np.ndarray]:
    """``bench.synthetic_data`` with every column some learner reads besides the five: Balanced
    Replay's density-ratio samples (both sides the draw of ``other_seed``) and Cal-QL's
    returns-to-go (20 × that draw's rewards)."""
    batch = synthetic_data(size, obs, act, seed=seed)
    other = synthetic_data(size, obs, act, seed=other_seed)
    for side in ("offline", "online"):
        batch[f"ratio_{side}_observations"], batch[f"ratio_{side}_actions"] = other["observations"], other["actions"]
    batch["returns_to_go"] = 20.0 * other["rewards"]  # Cal-QL's bound
    return batch


def prepared_on_synthetic_data(
    config: Any, observation_dim: int, action_dim: int, size: int = 100_000
) -> tuple[Any, dict[str, np.ndarray]]:
    """The benchmark's data and ``config`` with its learner's data-dependent settings drawn from
    it (``Learner.prepare``), so that what a run computes from its dataset (Cal-QL's observation
    normalisation) is timed too."""
    data = synthetic_data(size, observation_dim, action_dim)
    dataset = cast(Dataset, types.SimpleNamespace(**data))  # the transition columns, under a Dataset's names
    return learners.learner_for(config).prepare(config, dataset), data


def update_cost(learner, state: Any, batch: dict, config: Any) -> dict:
    """XLA's own count of one compiled update: floating-point operations and bytes accessed.
    Hardware-independent, so ``flops × updates_per_sec`` tells how close a machine runs to its peak."""
    update = jax.jit(learner.update, static_argnames="config")
    analysis = update.lower(state, batch, jax.random.PRNGKey(0), config=config).compile().cost_analysis()
    analysis = analysis[0] if isinstance(analysis, (list, tuple)) else (analysis or {})
    return {
        "gflop_per_update": float(analysis.get("flops", float("nan"))) / 1e9,
        "mbytes_per_update": float(analysis.get("bytes accessed", float("nan"))) / 1e6,
    }


def bench_updates(
    algo: str,
    num_critics: int,
    steps: int,
    batch_size: int = 256,
    hidden_dims=(256, 256, 256),
    observation_dim: int = 17,
    action_dim: int = 6,
    compute_dtype: str = "float32",
    fused: int = 1,
    seeds: int = 1,
) -> dict:
    """:func:`time_updates` of ``algo``'s benchmark learner (:func:`bench_config`)."""
    config = bench_config(algo, num_critics, batch_size, hidden_dims, compute_dtype)
    return {
        **time_updates(config, steps, observation_dim, action_dim, fused, seeds),
        "algo": algo,
        "num_critics": num_critics,
        "batch_size": batch_size,
        "hidden_dims": list(hidden_dims),
        "compute_dtype": compute_dtype,
    }


def time_updates(
    config: Any, steps: int, observation_dim: int, action_dim: int, fused: int = 1, seeds: int = 1
) -> dict:
    """Updates per second of ``config``'s learner after compilation, for ``seeds`` seeds vmapped
    in one process (the sweep's and ``--seeds``' path), on synthetic data. ``fused = 1`` times one
    jitted call per update with host batches (the online loop's update path); ``fused > 1`` times
    lax.scan chunks sampling on device (the offline loop's path). ``seed_updates_per_sec`` =
    seeds × updates_per_sec."""
    learner, batch_size = learners.learner_for(config), config.batch_size
    config, data = prepared_on_synthetic_data(config, observation_dim, action_dim)
    states = learners.stack(
        [learner.create(jax.random.PRNGKey(k), observation_dim, action_dim, config) for k in range(seeds)]
    )
    keys = jax.random.split(jax.random.PRNGKey(1), seeds)
    if fused > 1:
        dev = {k: jnp.asarray(v) for k, v in data.items()}
        calls = max(1, steps // fused)

        def call(states, i):
            return learners.update_many_seeds(learner, states, dev, learners.fold_in_seeds(keys, i), config, fused)[0]

        done = calls * fused
    else:
        rng = np.random.default_rng(0)

        def call(states, i):
            idx = rng.integers(0, 100_000, (seeds, batch_size))
            batch = {k: v[idx] for k, v in data.items()}
            return learners.update_seeds(learner, states, batch, learners.fold_in_seeds(keys, i), config)[0]

        calls = done = steps
    states = call(states, 10**6)  # compile (a key index the timed calls do not use)
    jax.block_until_ready(states)
    start = time.perf_counter()
    for i in range(calls):
        states = call(states, i)
    jax.block_until_ready(states)
    elapsed = time.perf_counter() - start
    cost = update_cost(learner, learners.unstack(states, 0), {k: v[:batch_size] for k, v in data.items()}, config)
    return {
        **cost,
        "gflop_per_sec": cost["gflop_per_update"] * done * seeds / elapsed,
        "steps": done,
        "seeds": seeds,
        "fused": fused,
        "seconds": elapsed,
        "updates_per_sec": done / elapsed,
        "seed_updates_per_sec": seeds * done / elapsed,
        "backend": jax.default_backend(),
    }


def steady_rate(records: list[dict], rate_key: str) -> float:
    """Steps per second between the first and the last of a loop's log lines, whose ``rate_key``
    is the cumulative rate since the loop started (``elapsed(step) = step / rate``): the loop's
    speed with what came before the first line (compilation, warm-up) left out."""
    first, last = records[0], records[-1]
    seconds = last["step"] / last[rate_key] - first["step"] / first[rate_key]
    return (last["step"] - first["step"]) / seconds
