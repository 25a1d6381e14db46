"""Cal-QL against its definition (docs/algorithms.md, "Cal-QL"): returns-to-go at episode ends
and timeouts, the lower bound, the backups, CORL's α loss, order and state normalisation, the
calibration switched off online (CORL) or kept with online episodes stored whole (the official
code's option)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from enoto.agents import sacn
from enoto.bench import synthetic_data
from enoto.data.dataset import returns_to_go
from enoto.ensemble.networks import tanh_gaussian_sample
from enoto.envs import make_env
from enoto.run import checkpoints, methods
from enoto.run.methods import build_run_config
from enoto.run.training import PhaseContext, finetune

CALQL = sacn.SACNConfig(
    num_critics=2,
    hidden_dims=(16, 16),
    batch_size=8,
    cql_num_samples=3,
    conservative_weight=5.0,
    conservative_reduction="sum",
    backup="max",
    cql_lower_bound="returns_to_go",
)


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
    _, plain = sacn.update_jit(
        state, _batch(1000.0), jax.random.PRNGKey(1), dataclasses.replace(CALQL, cql_lower_bound="none")
    )
    assert 990 < float(info["conservative_penalty"]) < 1015 and abs(float(plain["conservative_penalty"])) < 20


def test_max_backup_takes_the_best_of_n_policy_samples():
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, CALQL)
    batch, key = _batch(0.0), jax.random.PRNGKey(4)
    _, info = sacn.update_jit(state, batch, key, CALQL)
    k_next = jax.random.split(key, 4)[0]
    mean, log_std = state.actor.apply_fn(state.actor.params, batch["next_observations"])
    shape = (3, *mean.shape)
    samples, _ = tanh_gaussian_sample(k_next, jnp.broadcast_to(mean, shape), jnp.broadcast_to(log_std, shape))
    q = np.stack(
        [np.asarray(state.critic.apply_fn(state.target_critic_params, batch["next_observations"], a)) for a in samples]
    )  # (n, N, B), one sample at a time
    target = np.max(np.min(q, axis=1), axis=0)  # max over samples of the min over members
    y = np.asarray(batch["rewards"]) + 0.99 * (1 - np.asarray(batch["terminals"])) * target
    assert float(info["target_q"]) == pytest.approx(float(np.mean(y)), rel=1e-5)


def test_with_the_bound_kept_online_episodes_enter_the_buffer_when_they_end_with_their_returns_to_go(
    monkeypatch, hopper_file
):
    """The official code's online Cal-QL (``--set online.cql_lower_bound=returns_to_go``)."""
    from enoto import data
    from enoto.replay import buffer as replay

    run = build_run_config(
        "calql",
        "Hopper-v5",
        str(hopper_file),
        preset="smoke",
        overrides={"online_steps": 120, "learning_starts": 100, "online.cql_lower_bound": "returns_to_go"},
    )
    assert run.offline_ratio == 0.5 and run.online.cql_lower_bound == "returns_to_go"
    buffers = []
    real_buffer = replay.new_buffer
    monkeypatch.setattr(replay, "new_buffer", lambda *a, **k: buffers.append(real_buffer(*a, **k)) or buffers[-1])
    dataset = data.load(str(hopper_file))
    online = sacn.prepare(run.online, dataset)
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, online)
    finetune(
        state,
        online,
        make_env("Hopper-v5", seed=0),
        PhaseContext(run, None, None, make_env("Hopper-v5"), dataset, progress=False),
    )
    buf = buffers[0]
    assert 0 < len(buf) <= 120  # only whole episodes: the one in flight at the end is not stored
    a = {k: v[: len(buf)] for k, v in buf.arrays.items()}
    ends = np.flatnonzero(a["terminals"])  # random-ish Hopper episodes terminate early
    assert len(ends) and ends[-1] == len(buf) - 1
    ids = np.concatenate([[0], np.cumsum(a["terminals"][:-1])])
    np.testing.assert_allclose(a["returns_to_go"], returns_to_go(a["rewards"], a["terminals"], ids, 0.99), rtol=1e-5)


# --- CORL's defaults (algorithms/finetune/cal_ql.py) --------------------------------------------

CORL = sacn.SACNConfig(
    **{**methods.CAL_QL, "hidden_dims": (16, 16), "batch_size": 8, "cql_num_samples": 3, "initial_temperature": 0.5}
)


def test_the_method_switches_the_calibration_off_online_and_stores_steps_as_they_come(hopper_file):
    from enoto import data

    run = build_run_config("calql", "Hopper-v5", str(hopper_file), preset="smoke")
    assert run.offline.cql_lower_bound == "returns_to_go" and run.online.cql_lower_bound == "none"
    dataset = data.load(str(hopper_file))
    online = sacn.prepare(run.online, dataset)
    arrays = sacn.dataset_arrays(online, dataset)
    rp = sacn.make_replay(online, run, 11, 3, arrays, np.random.default_rng(0))
    assert "returns_to_go" not in rp.buffer.keys and "returns_to_go" not in arrays
    rp.add(np.zeros(11), np.zeros(3), 1.0, np.ones(11), 0.0)
    assert len(rp) == 1  # stored at once, no episode held back


def test_sampled_backup_is_one_policy_sample_without_entropy():
    cfg = dataclasses.replace(CORL, normalize_observations=False)
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, cfg)
    batch, key = _batch(0.0), jax.random.PRNGKey(4)
    _, info = sacn.update_jit(state, batch, key, cfg)
    mean, log_std = state.actor.apply_fn(state.actor.params, batch["next_observations"])
    a_next, _ = tanh_gaussian_sample(jax.random.split(key, 4)[0], mean, log_std)
    q = np.asarray(state.critic.apply_fn(state.target_critic_params, batch["next_observations"], a_next))  # (N, B)
    y = np.asarray(batch["rewards"]) + 0.99 * (1 - np.asarray(batch["terminals"])) * q.min(axis=0)
    assert float(info["target_q"]) == pytest.approx(float(np.mean(y)), rel=1e-5)


def test_corl_temperature_loss_is_log_alpha_times_the_entropy_gap():
    """CORL's −log α · mean(log π + H̄) on the actor step's log π (α = 0.5, so log α ≠ α)."""
    cfg = dataclasses.replace(CORL, normalize_observations=False)
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, cfg)
    _, info = sacn.update_jit(state, _batch(0.0), jax.random.PRNGKey(1), cfg)
    gap = float(info["entropy"]) + 2.0  # mean(−log π) − H̄, H̄ = −|A| = −2
    assert float(info["temperature_loss"]) == pytest.approx(np.log(0.5) * gap, rel=1e-5)
    log_alpha = jnp.asarray(0.3)
    grad = jax.grad(sacn.log_temperature_loss)(log_alpha, jnp.asarray([-1.0, 0.0]), -2.0)
    assert float(grad) == pytest.approx(0.5 + 2.0)  # the entropy gap, not α times it


def test_corl_actor_loss_reads_the_critics_before_their_step():
    cfg = dataclasses.replace(CORL, normalize_observations=False)
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, cfg)
    batch, key = _batch(0.0), jax.random.PRNGKey(2)
    _, info = sacn.update_jit(state, batch, key, cfg)
    mean, log_std = state.actor.apply_fn(state.actor.params, batch["observations"])
    actions, log_prob = tanh_gaussian_sample(jax.random.split(key, 4)[3], mean, log_std)
    q = state.critic.apply_fn(state.critic.params, batch["observations"], actions)  # the critics before the update
    expected = sacn.actor_loss(q, log_prob, 0.5, "min")  # α from before its step
    assert float(info["actor_loss"]) == pytest.approx(float(expected), rel=1e-5)


def test_corl_critics_have_two_hidden_layers_and_the_actor_keeps_hidden_dims():
    cfg = dataclasses.replace(CORL, hidden_dims=(16, 16, 16))
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, cfg)
    critic_kernels = [v.shape for v in jax.tree_util.tree_leaves(state.critic.params) if v.ndim == 3]
    actor_kernels = [v.shape for v in jax.tree_util.tree_leaves(state.actor.params) if v.ndim == 2]
    assert len(critic_kernels) == 3 and len(actor_kernels) == 4  # hidden layers + the output layer
    assert sacn.critic_hidden_dims(dataclasses.replace(CORL, critic_hidden_layers=None)) == (16, 16)


def test_normalised_observations_are_the_dataset_z_scores_everywhere(hopper_file):
    from enoto import data

    dataset = data.load(str(hopper_file))
    prepared = sacn.prepare(dataclasses.replace(CORL, hidden_dims=(16,)), dataset)
    obs = np.asarray(dataset.observations, np.float64)
    np.testing.assert_allclose(prepared.observation_mean, obs.mean(0), rtol=1e-6)
    np.testing.assert_allclose(prepared.observation_std, obs.std(0) + 1e-3, rtol=1e-6)
    mu, sigma = np.asarray(prepared.observation_mean, np.float32), np.asarray(prepared.observation_std, np.float32)
    plain_cfg = dataclasses.replace(prepared, normalize_observations=False)
    normed = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, prepared)
    plain = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, plain_cfg)
    raw = {k: jnp.asarray(v) for k, v in synthetic_data(8, 11, 3, 1).items()}
    raw["returns_to_go"] = jnp.zeros(8)
    scaled = {
        **raw,
        "observations": (raw["observations"] - mu) / sigma,
        "next_observations": (raw["next_observations"] - mu) / sigma,
    }
    a, info_a = sacn.update_jit(normed, raw, jax.random.PRNGKey(3), prepared)
    b, info_b = sacn.update_jit(plain, scaled, jax.random.PRNGKey(3), plain_cfg)
    np.testing.assert_allclose(float(info_a["critic_loss"]), float(info_b["critic_loss"]), rtol=1e-5)
    np.testing.assert_allclose(float(info_a["actor_loss"]), float(info_b["actor_loss"]), rtol=1e-5)
    np.testing.assert_allclose(
        sacn.eval_action(a, raw["observations"]), sacn.eval_action(b, scaled["observations"]), rtol=1e-5, atol=1e-6
    )
    online = sacn.switch_to_online(a, dataclasses.replace(prepared, observation_mean=None, observation_std=None))
    assert online.observation_stats is a.observation_stats  # the statistics travel with the networks
    with pytest.raises(ValueError, match="dataset"):
        sacn.prepare(CORL, None)


def test_checkpoints_keep_the_statistics_and_old_ones_load_unnormalised(tmp_path, hopper_file):
    import flax.serialization

    from enoto import data

    prepared = sacn.prepare(dataclasses.replace(CORL, hidden_dims=(16,)), data.load(str(hopper_file)))
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, prepared)
    path = checkpoints.save(
        tmp_path / "c.ckpt", state, dataclasses.replace(prepared, observation_mean=None, observation_std=None)
    )
    again, _, _ = checkpoints.load(path)  # saved beside an unprepared config, as the API's save does
    np.testing.assert_array_equal(again.observation_stats["mean"], state.observation_stats["mean"])
    plain = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, sacn.SACNConfig(num_critics=2, hidden_dims=(16,)))
    old = flax.serialization.to_state_dict(plain)
    del old["observation_stats"]  # a state written before the field existed
    assert flax.serialization.from_state_dict(plain, old).observation_stats is None
