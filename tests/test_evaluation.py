"""Evaluation by definition: the episodes' seeds, returns, lengths and success rate."""

import gymnasium as gym
import jax
import numpy as np
import pytest

from enoto.agents import sacn
from enoto.run.evaluation import evaluate
from enoto.run.methods import build_run_config


class _Scripted(gym.Env):
    """Episode lengths and successes set by the reset seed: seed s lasts 3 + s % 4 steps with
    reward 1 each, and reports ``info["success"]`` on one middle step only when s % 3 == 0."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (11,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def reset(self, seed=None, options=None):
        self.seed_, self.t = seed, 0
        return np.zeros(11, np.float32), {}

    def step(self, action):
        assert np.all(np.abs(action) <= 1.0)
        self.t += 1
        length = 3 + self.seed_ % 4
        info = {"success": self.seed_ % 3 == 0 and self.t == 2}
        return np.zeros(11, np.float32), 1.0, self.t == length, False, info


@pytest.mark.parametrize("seed,episodes", [(0, 6), (5, 4)])
def test_evaluation_seeds_its_episodes_and_counts_a_success_reached_at_any_step(seed, episodes):
    run = build_run_config("sac", "Hopper-v5", None, preset="smoke")
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.online)
    out = evaluate(state, _Scripted(), episodes, seed, "Hopper-v5")
    seeds = np.arange(seed, seed + episodes)
    lengths = 3 + seeds % 4
    assert out["return"] == pytest.approx(lengths.mean()) and out["episode_length"] == pytest.approx(lengths.mean())
    assert out["return_std"] == pytest.approx(lengths.std())
    assert out["success_rate"] == pytest.approx(np.mean(seeds % 3 == 0))  # 2/6 and 1/4: neither 0 nor 1


def test_a_task_without_success_reports_no_success_rate():
    class NoSuccess(_Scripted):
        def step(self, action):
            obs, reward, terminated, truncated, info = super().step(action)
            return obs, reward, terminated, truncated, {}

    run = build_run_config("sac", "Hopper-v5", None, preset="smoke")
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.online)
    assert "success_rate" not in evaluate(state, NoSuccess(), 2, 0, "Hopper-v5")
