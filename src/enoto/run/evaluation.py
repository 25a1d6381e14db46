"""Evaluation: episodes with the deterministic policy tanh(μ(s)), never the exploration rule."""

from __future__ import annotations

from typing import Any, cast

import gymnasium as gym
import jax.numpy as jnp
import numpy as np

from enoto.agents import learner as learners
from enoto.envs import normalized_score, reference_scores


def evaluate(
    state, env: gym.Env, num_episodes: int, seed: int, env_id: str, metadata: dict | None = None
) -> dict[str, Any]:
    """Mean undiscounted return over ``num_episodes`` episodes, and its normalised score.

    Episodes are seeded ``seed, seed + 1, …`` so that evaluations are reproducible. A task
    whose steps report ``info["success"]`` (the mazes) also gets ``success_rate``, the share of
    episodes that reached the goal.
    """
    returns, lengths, successes = [], [], []
    for episode in range(num_episodes):
        obs, _ = env.reset(seed=seed + episode)
        done, total, steps, success = False, 0.0, 0, None
        while not done:
            action = np.asarray(learners.eval_action(state, jnp.asarray(obs, jnp.float32)))
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            steps += 1
            done = terminated or truncated
            if "success" in info:
                success = bool(success) or bool(info["success"])
        returns.append(total)
        lengths.append(steps)
        successes.append(success)
    mean_return = float(np.mean(returns))
    score = normalized_score(env_id, mean_return, metadata)
    ref = None if score is None else reference_scores(env_id, metadata)  # a task with a score has them
    return {
        "return": mean_return,
        "return_std": float(np.std(returns)),
        "normalized_score": None if score is None else float(score),
        "reference": None if ref is None else ref[2],
        "episode_length": float(np.mean(lengths)),
        **({"success_rate": float(np.mean(cast(list[bool], successes)))} if None not in successes else {}),
    }
