"""SAC-N's properties stated directly, so that regenerating the update pins cannot accept their
loss: the actor against the members' minimum, the backup from the target critics row by row,
members initialised apart, and each seed its own networks."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import tiny_batch

from enoto.agents import learner as learners
from enoto.agents import sacn
from enoto.ensemble.networks import deterministic_action, tanh_gaussian_sample

SMALL = sacn.SACNConfig(num_critics=4, hidden_dims=(16, 16), batch_size=8)


def test_the_actor_loss_reads_the_members_minimum():
    q = jnp.asarray([[1.0, 5.0], [3.0, -2.0], [2.0, 0.0]])  # (N=3, B=2): min (1, -2), mean (2, 1)
    log_prob, alpha = jnp.asarray([0.5, -0.5]), jnp.asarray(0.2)
    expected = np.mean(0.2 * np.asarray([0.5, -0.5]) - np.asarray([1.0, -2.0]))
    assert float(sacn.actor_loss(q, log_prob, alpha, "min")) == np.float32(expected)
    assert SMALL.actor_q_reduction == "min"


@pytest.mark.parametrize("backup", ["soft", "sampled", "deterministic", "max"])
def test_the_backup_reads_the_target_critics_row_by_row(backup):
    """y = r + γ(1 − d) V(s') per row, V from the target critics (moved away from the online
    ones, so that reading the online critics fails), for every backup."""
    cfg = dataclasses.replace(SMALL, backup=backup, target_rule="min")
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, cfg)
    moved = jax.tree_util.tree_map(lambda p: p + 0.3 * jnp.sign(p), state.target_critic_params)
    state = state.replace(target_critic_params=moved)  # target and online critics now differ
    batch = tiny_batch()
    batch["terminals"] = jnp.asarray([0, 1, 0, 0, 1, 0, 0, 0], jnp.float32)
    k_next, alpha = jax.random.PRNGKey(1), jnp.asarray(0.1)
    y, _ = sacn.bellman_target(state, batch, (k_next, jax.random.PRNGKey(2)), alpha, cfg)
    next_obs = batch["next_observations"]
    mean, log_std = state.actor.apply_fn(state.actor.params, next_obs)

    def values(params):  # (B,): the min over members of Q at the backup's next actions
        if backup == "deterministic":
            return np.asarray(state.critic.apply_fn(params, next_obs, deterministic_action(mean))).min(axis=0)
        if backup == "max":
            n = cfg.cql_num_samples
            a, _ = tanh_gaussian_sample(
                k_next, jnp.broadcast_to(mean, (n, *mean.shape)), jnp.broadcast_to(log_std, (n, *log_std.shape))
            )
            q = [np.asarray(state.critic.apply_fn(params, next_obs, a[k])).min(axis=0) for k in range(n)]
            return np.max(q, axis=0)
        a, log_prob = tanh_gaussian_sample(k_next, mean, log_std)
        v = np.asarray(state.critic.apply_fn(params, next_obs, a)).min(axis=0)
        return v - float(alpha) * np.asarray(log_prob) if backup == "soft" else v

    from_target, from_online = values(moved), values(state.critic.params)
    expected = np.asarray(batch["rewards"]) + 0.99 * (1 - np.asarray(batch["terminals"])) * from_target
    np.testing.assert_allclose(np.asarray(y), expected, rtol=1e-4, atol=1e-5)
    assert np.abs(from_online - from_target).min() > 1e-3  # the rows tell the two apart


def test_members_start_apart_and_the_targets_start_equal():
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, SMALL)
    for leaf, target in zip(
        jax.tree_util.tree_leaves(state.critic.params), jax.tree_util.tree_leaves(state.target_critic_params)
    ):
        members = np.asarray(leaf).reshape(SMALL.num_critics, -1)
        assert all(not np.allclose(members[i], members[j]) for i in range(4) for j in range(i + 1, 4))
        np.testing.assert_array_equal(np.asarray(leaf), np.asarray(target))


def test_each_seed_trained_together_gets_its_own_networks():
    from enoto.envs import env_spec, make_env
    from enoto.run.experiment import _fresh
    from enoto.run.methods import build_run_config

    run = build_run_config("sac", "Hopper-v5", None, preset="smoke")
    spec = env_spec(make_env("Hopper-v5"))
    states = _fresh([dataclasses.replace(run, seed=s) for s in (0, 1)], spec, run.online)
    alone = [
        sacn.create_agent(jax.random.PRNGKey(s), spec.observation_dim, spec.action_dim, run.online) for s in (0, 1)
    ]
    for k in (0, 1):
        mine = learners.unstack(states, k)
        for a, b in zip(jax.tree_util.tree_leaves(mine.actor.params), jax.tree_util.tree_leaves(alone[k].actor.params)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    first = jax.tree_util.tree_leaves(learners.unstack(states, 0).critic.params)[0]
    second = jax.tree_util.tree_leaves(learners.unstack(states, 1).critic.params)[0]
    assert not np.allclose(np.asarray(first), np.asarray(second))
