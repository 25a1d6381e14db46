"""The backups of IQL, PEX, AWAC and BR read the target critics, row by row: on an agent whose
target critics were moved away from its online ones, every row of the target changes with the
target critics and none with the online critics, and each update's logged loss is the one that
target gives. (SAC-N's and Cal-QL's backups: tests/test_sacn_properties.py; LAPO's:
tests/test_lapo.py.)"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import tiny_batch

from enoto.agents import awac, br, iql, pex


def _moved(params, scale=0.3):
    return jax.tree_util.tree_map(lambda p: p + scale * jnp.sign(p) + 0.05, params)


def _apart(state):
    """The agent with its target critics moved off its online critics."""
    return state.replace(target_critic_params=_moved(state.target_critic_params))


def _online_changed(state):
    """The same agent with other online critics (its target critics kept)."""
    return state.replace(critic=state.critic.replace(params=_moved(state.critic.params, -0.2)))


def _target_is_online(state):
    return state.replace(target_critic_params=state.critic.params)


def _rows_follow_the_target_critics(target_of, state):
    y = np.asarray(target_of(state))
    np.testing.assert_array_equal(np.asarray(target_of(_online_changed(state))), y)  # online critics unread
    assert np.abs(np.asarray(target_of(_target_is_online(state))) - y).min() > 1e-4  # every row reads Q̄


IQL = iql.IQLConfig(hidden_dims=(16, 16), batch_size=8)
PEX_ONLINE = dataclasses.replace(pex.PEXConfig(hidden_dims=(16, 16), batch_size=8), expand=True)


@pytest.mark.parametrize("name", ["iql", "pex"])
def test_the_value_regression_reads_the_target_critics(name):
    """V's expectile target min_i Q̄_i(s, a), offline (IQL) and online (PEX's expanded update)."""
    batch = tiny_batch()
    if name == "iql":
        config, state = IQL, _apart(iql.create_agent(jax.random.PRNGKey(0), 5, 2, IQL))
    else:
        base = pex.create_agent(jax.random.PRNGKey(0), 5, 2, PEX_ONLINE)
        config, state = PEX_ONLINE, _apart(pex.switch_to_online(base, PEX_ONLINE, "reset"))
    obs, actions = batch["observations"], batch["actions"]
    _rows_follow_the_target_critics(lambda s: iql.target_q(s, obs, actions), state)

    v = state.value.apply_fn(state.value.params, obs)
    expected = iql.expectile_loss(iql.target_q(state, obs, actions) - v, config.expectile)
    online_read = iql.expectile_loss(iql.target_q(_target_is_online(state), obs, actions) - v, config.expectile)
    _, info = (iql.update if name == "iql" else pex.update)(state, batch, jax.random.PRNGKey(1), config)
    assert float(info["value_loss"]) == pytest.approx(float(expected), rel=1e-5)
    assert abs(float(online_read) - float(expected)) > 1e-3 * abs(float(expected))


@pytest.mark.parametrize("backup", ["squashed", "soft", "plain"])
def test_awacs_backup_reads_the_target_critics(backup):
    config = awac.AWACConfig(hidden_dims=(16, 16), batch_size=8, backup=backup)
    state = _apart(awac.create_agent(jax.random.PRNGKey(0), 5, 2, config))
    batch = tiny_batch()
    batch["terminals"] = jnp.asarray([0, 1, 0, 0, 0, 0, 1, 0], jnp.float32)
    key = jax.random.PRNGKey(1)
    k_next = jax.random.split(key)[0]

    def y_of(s):
        return awac.bellman_target(s, batch, k_next, config)[0]

    y = np.asarray(y_of(state))
    np.testing.assert_array_equal(np.asarray(y_of(_online_changed(state))), y)
    apart = np.abs(np.asarray(y_of(_target_is_online(state))) - y)
    ended = np.asarray(batch["terminals"]) == 1
    assert apart[~ended].min() > 1e-4 and apart[ended].max() == 0  # a termination reads no critic
    _, info = awac.update(state, batch, key, config)
    assert float(info["target_q"]) == pytest.approx(float(y.mean()), rel=1e-5, abs=1e-6)


def test_balanced_replays_online_backup_reads_each_agents_target_critics():
    offline = br.BRConfig(num_agents=3, hidden_dims=(16, 16), batch_size=8, conservative_weight=5.0, cql_num_samples=3)
    online = dataclasses.replace(offline, conservative_weight=0.0)
    state = br.create_agent(jax.random.PRNGKey(0), 5, 2, offline)
    state = br.switch_to_online(state, online, "reset")
    state = state.replace(agents=_apart(state.agents))
    batch = tiny_batch()
    other = tiny_batch(seed=100)
    batch.update(
        ratio_offline_observations=batch["observations"],
        ratio_offline_actions=batch["actions"],
        ratio_online_observations=other["observations"],
        ratio_online_actions=other["actions"],
    )
    key = jax.random.PRNGKey(1)
    k_next = jax.random.split(key)[0]
    alpha = state.temperature.apply_fn(state.temperature.params)

    def y_of(agents):
        return br.bellman_target(agents, batch, k_next, alpha, online.discount)  # (A, B)

    _rows_follow_the_target_critics(y_of, state.agents)
    assert np.asarray(y_of(state.agents)).shape == (3, 8)
    _, info = jax.jit(br.update, static_argnames="config")(state, batch, key, online)
    assert float(info["target_q"]) == pytest.approx(float(np.mean(y_of(state.agents))), rel=1e-5, abs=1e-6)
