"""Every learner's Bellman target stops at a termination: with d = 1 on every row the target is the
(transformed) reward alone, whatever the next state's value; with d = 0 it is not."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import tiny_batch

from enoto.agents import awac, iql, pex
from enoto.agents import learner as learners

CONFIGS = {
    "iql": iql.IQLConfig(hidden_dims=(16, 16), batch_size=8),
    "awac": awac.AWACConfig(hidden_dims=(16, 16), batch_size=8),
    "pex": pex.PEXConfig(hidden_dims=(16, 16), batch_size=8),
}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_the_target_is_the_reward_alone_at_a_termination(name):
    config = CONFIGS[name]
    learner = learners.learner_for(config)
    state = learner.create(jax.random.PRNGKey(0), 5, 2, config)
    batch = tiny_batch()
    rewards = np.asarray(batch["rewards"]) * getattr(config, "reward_scale", 1.0) + getattr(config, "reward_shift", 0.0)
    ended = dict(batch, terminals=jnp.ones_like(batch["terminals"]))
    going = dict(batch, terminals=jnp.zeros_like(batch["terminals"]))
    _, info_ended = learner.update(state, ended, jax.random.PRNGKey(1), config)
    _, info_going = learner.update(state, going, jax.random.PRNGKey(1), config)
    assert float(info_ended["target_q"]) == pytest.approx(float(rewards.mean()), rel=1e-5, abs=1e-6)
    assert abs(float(info_going["target_q"]) - float(rewards.mean())) > 1e-3  # γ V(s') counts when d = 0
