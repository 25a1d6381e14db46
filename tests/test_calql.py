"""Cal-QL against its definition (docs/algorithms.md, "Cal-QL"): returns-to-go at episode ends
and timeouts, the lower bound, the max backup, online episodes stored whole, the CLI."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from enoto.agents import sacn
from enoto.bench import synthetic_data
from enoto.data.dataset import returns_to_go
from enoto.envs import make_env
from enoto.methods import build_run_config
from enoto.networks import tanh_gaussian_sample
from enoto.training import PhaseContext, finetune

CALQL = sacn.SACNConfig(num_critics=2, hidden_dims=(16, 16), batch_size=8, cql_num_samples=3, conservative_weight=5.0,
                        conservative_reduction="sum", backup="max", cql_lower_bound="returns_to_go")


def _batch(rtg, seed=0):
    batch = {k: jnp.asarray(v) for k, v in synthetic_data(8, 5, 2, seed).items()}
    batch["returns_to_go"] = jnp.full((8,), rtg, jnp.float32)
    return batch


def test_returns_to_go_stop_at_episode_ends_terminals_and_timeouts():
    rewards = np.asarray([1.0, 2.0, 3.0, 10.0, 20.0, 5.0])
    terminals = np.asarray([0, 0, 1, 0, 0, 0], np.float32)  # episode 0 terminates, episode 1 times out
    ids = np.asarray([0, 0, 0, 1, 1, 2])
    g = returns_to_go(rewards, terminals, ids, 0.5)
    np.testing.assert_allclose(g, [1 + 0.5 * (2 + 0.5 * 3), 2 + 0.5 * 3, 3, 10 + 0.5 * 20, 20, 5])


def test_a_bound_below_every_q_changes_nothing():
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, CALQL)
    bounded, info_b = sacn.update_jit(state, _batch(-1e9), jax.random.PRNGKey(1), CALQL)
    plain_config = dataclasses.replace(CALQL, cql_lower_bound="none")
    plain, info_p = sacn.update_jit(state, _batch(-1e9), jax.random.PRNGKey(1), plain_config)
    assert float(info_b["conservative_penalty"]) == float(info_p["conservative_penalty"])
    jax.tree_util.tree_map(np.testing.assert_array_equal, bounded.critic.params, plain.critic.params)


def test_a_bound_above_the_policy_values_sets_them():
    """With G = 1000 ≫ Q, the policy terms of the logsumexp are 1000 − log π: the penalty is
    1000 + log Σ_k (π(a_k)⁻¹ …) − Q(s, a), within a few units of 1000."""
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, CALQL)
    _, info = sacn.update_jit(state, _batch(1000.0), jax.random.PRNGKey(1), CALQL)
    _, plain = sacn.update_jit(state, _batch(1000.0), jax.random.PRNGKey(1),
                               dataclasses.replace(CALQL, cql_lower_bound="none"))
    assert 990 < float(info["conservative_penalty"]) < 1015 and abs(float(plain["conservative_penalty"])) < 20


def test_max_backup_takes_the_best_of_n_policy_samples():
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, CALQL)
    batch, key = _batch(0.0), jax.random.PRNGKey(4)
    _, info = sacn.update_jit(state, batch, key, CALQL)
    k_next = jax.random.split(key, 4)[0]
    mean, log_std = state.actor.apply_fn(state.actor.params, batch["next_observations"])
    shape = (3, *mean.shape)
    samples, _ = tanh_gaussian_sample(k_next, jnp.broadcast_to(mean, shape), jnp.broadcast_to(log_std, shape))
    q = np.stack([np.asarray(state.critic.apply_fn(state.target_critic_params, batch["next_observations"], a))
                  for a in samples])  # (n, N, B), one sample at a time
    target = np.max(np.min(q, axis=1), axis=0)  # max over samples of the min over members
    y = np.asarray(batch["rewards"]) + 0.99 * (1 - np.asarray(batch["terminals"])) * target
    assert float(info["target_q"]) == pytest.approx(float(np.mean(y)), rel=1e-5)


def test_online_episodes_enter_the_buffer_when_they_end_with_their_returns_to_go(monkeypatch, hopper_file):
    from enoto import data, replay

    run = build_run_config("calql", "Hopper-v5", str(hopper_file), preset="smoke",
                           overrides={"online_steps": 120, "learning_starts": 100})
    assert run.offline_ratio == 0.5 and run.online.cql_lower_bound == "returns_to_go"
    buffers = []
    real_buffer = replay.new_buffer
    monkeypatch.setattr(replay, "new_buffer", lambda *a, **k: buffers.append(real_buffer(*a, **k)) or buffers[-1])
    dataset = data.load(str(hopper_file))
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.online)
    finetune(state, run.online, make_env("Hopper-v5", seed=0),
             PhaseContext(run, None, None, make_env("Hopper-v5"), dataset, progress=False))
    buf = buffers[0]
    assert 0 < len(buf) <= 120  # only whole episodes: the one in flight at the end is not stored
    a = {k: v[: len(buf)] for k, v in buf.arrays.items()}
    ends = np.flatnonzero(a["terminals"])  # random-ish Hopper episodes terminate early
    assert len(ends) and ends[-1] == len(buf) - 1
    ids = np.concatenate([[0], np.cumsum(a["terminals"][:-1])])
    np.testing.assert_allclose(a["returns_to_go"], returns_to_go(a["rewards"], a["terminals"], ids, 0.99), rtol=1e-5)

