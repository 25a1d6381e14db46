"""IQL against its definition (docs/algorithms.md, "IQL"), through the learner interface, the
switch, checkpoints, several seeds at once, the CLI, a sweep and the API."""

import dataclasses
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import tiny_batch

from enoto.agents import iql
from enoto.agents import learner as learners
from enoto.data import Dataset
from enoto.ensemble.networks import gaussian_log_prob
from enoto.run import checkpoints
from enoto.run.methods import build_run_config, run_config_from_json

SMALL = iql.IQLConfig(hidden_dims=(16, 16), batch_size=8)


def _agent(config=SMALL, seed=0):
    return iql.create_agent(jax.random.PRNGKey(seed), 5, 2, config)


def test_expectile_loss_by_hand():
    u = jnp.asarray([2.0, -1.0, 0.5, -3.0])
    expected = np.mean([0.7 * 4.0, 0.3 * 1.0, 0.7 * 0.25, 0.3 * 9.0])
    assert float(iql.expectile_loss(u, 0.7)) == pytest.approx(expected)
    assert float(iql.expectile_loss(u, 0.5)) == pytest.approx(0.5 * float(jnp.mean(u**2)))  # τ = ½: half the MSE


def test_awr_weights_are_clipped_and_the_actor_loss_weights_log_probs():
    adv = jnp.asarray([0.0, 1.0, 10.0])
    w = iql.awr_weights(adv, 3.0, 100.0)
    np.testing.assert_allclose(w, [1.0, np.exp(3.0), 100.0], rtol=1e-6)
    logp = jnp.asarray([-1.0, -2.0, 0.5])
    assert float(iql.awr_actor_loss(logp, w)) == pytest.approx(-np.mean(np.asarray(w) * np.asarray(logp)), rel=1e-6)


def test_critic_loss_sums_members_and_averages_thetiny_batch():
    q = jnp.asarray([[1.0, 2.0], [0.0, 4.0]])
    y = jnp.asarray([1.0, 1.0])
    assert float(iql.critic_loss(q, y)) == pytest.approx(np.mean([0.0, 1.0]) + np.mean([1.0, 9.0]))


@pytest.mark.parametrize(
    "advantage_value,critic_target_value",
    [("before_step", "before_step"), ("updated", "updated"), ("before_step", "updated"), ("updated", "before_step")],
)
def test_one_update_computes_each_loss_with_the_chosen_v(advantage_value, critic_target_value):
    """V from the initial V and target Q; π's advantage and Q's target against V before its step
    (PEX's code, the default) or the V just stepped (ikostrikov's order)."""
    state, batch = _agent(), tiny_batch()
    config = dataclasses.replace(
        SMALL,
        reward_scale=2.0,
        reward_shift=-1.0,
        advantage_value=advantage_value,
        critic_target_value=critic_target_value,
    )
    new, info = iql.update(state, batch, jax.random.PRNGKey(0), config)
    obs, act = batch["observations"], batch["actions"]
    q_target = np.min(np.asarray(state.critic.apply_fn(state.target_critic_params, obs, act)), axis=0)
    u = q_target - np.asarray(state.value.apply_fn(state.value.params, obs))
    assert float(info["value_loss"]) == pytest.approx(np.mean(np.where(u > 0, 0.7, 0.3) * u**2), rel=1e-5)
    v_params = {"before_step": state.value.params, "updated": new.value.params}
    w = np.minimum(np.exp(3.0 * (q_target - np.asarray(state.value.apply_fn(v_params[advantage_value], obs)))), 100.0)
    mean, log_std = state.actor.apply_fn(state.actor.params, obs)
    logp = np.asarray(gaussian_log_prob(act, mean, log_std))
    assert float(info["actor_loss"]) == pytest.approx(-np.mean(w * logp), rel=1e-5)
    next_v = np.asarray(state.value.apply_fn(v_params[critic_target_value], batch["next_observations"]))
    y = 2.0 * np.asarray(batch["rewards"]) - 1.0 + 0.99 * (1 - np.asarray(batch["terminals"])) * next_v
    q = np.asarray(state.critic.apply_fn(state.critic.params, obs, act))
    assert float(info["critic_loss"]) == pytest.approx(np.sum(np.mean((q - y[None]) ** 2, axis=1)), rel=1e-5)
    # every network moved; the target critics moved by τ towards the updated critics
    for old, upd in ((state.actor, new.actor), (state.critic, new.critic), (state.value, new.value)):
        assert not checkpoints.params_equal(old.params, upd.params)
    expected_target = jax.tree_util.tree_map(
        lambda p, t: 0.005 * p + 0.995 * t, new.critic.params, state.target_critic_params
    )
    jax.tree_util.tree_map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6), new.target_critic_params, expected_target
    )
    assert int(new.step) == 1


def test_the_defaults_are_pex_codes_update():
    assert (SMALL.advantage_value, SMALL.critic_target_value) == ("before_step", "before_step")
    assert (SMALL.clip_sample, SMALL.switch_target, SMALL.reward_normalization) == (False, "critic", "none")


def test_return_range_normalisation_reads_the_dataset():
    config = dataclasses.replace(SMALL, reward_normalization="return_range")
    dataset = Dataset(
        *(np.zeros((1, 1)) for _ in range(7)),
        episode_returns=np.asarray([10.0, 260.0, 50.0]),
        episode_lengths=np.asarray([1, 1, 1]),
    )
    assert iql.prepare(config, dataset).reward_scale == pytest.approx(1000.0 / 250.0)
    assert iql.prepare(SMALL, None) is SMALL
    with pytest.raises(ValueError, match="needs the offline dataset"):
        iql.prepare(config, None)


def test_cosine_decay_brings_the_actor_rate_to_zero():
    config = dataclasses.replace(SMALL, actor_lr_decay_steps=3)
    data = tiny_batch(0, 64)
    state, _ = learners.update_many(iql.LEARNER, _agent(config), data, jax.random.PRNGKey(0), config, 3)
    after, _ = learners.update_many(iql.LEARNER, state, data, jax.random.PRNGKey(1), config, 2)
    assert checkpoints.params_equal(state.actor.params, after.actor.params)  # lr = 0 after the decay
    assert not checkpoints.params_equal(state.value.params, after.value.params)


def test_exploration_is_the_unclipped_sample_unless_asked_and_evaluation_is_the_mean():
    state = _agent()
    obs = jnp.asarray(np.random.default_rng(0).normal(size=(5,)), jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(0), 256)
    for clip in (False, True):
        config = dataclasses.replace(SMALL, clip_sample=clip)
        a = np.asarray(jax.vmap(lambda k: iql.LEARNER.explore(state, obs, k, 0, config))(keys))
        assert a.shape == (256, 2) and a.std(axis=0).min() > 0.1  # σ = 1 at start
        assert np.all(np.abs(a) <= 1.0) == clip  # PEX's IQL_online steps with the sample as drawn
    mean, _ = state.actor.apply_fn(state.actor.params, obs)
    np.testing.assert_array_equal(learners.eval_action(state, obs), mean)  # the Gaussian mean tanh(m(s))


@pytest.mark.parametrize("mode", ["restore", "reset"])
def test_switch_keeps_every_network_and_restores_or_resets_the_optimisers(mode):
    offline = dataclasses.replace(SMALL, actor_lr_decay_steps=100)
    state, _ = learners.update_many(iql.LEARNER, _agent(offline), tiny_batch(0, 64), jax.random.PRNGKey(0), offline, 3)
    switched = iql.switch_to_online(state, SMALL, mode)
    for part in ("actor", "critic", "value"):
        assert checkpoints.params_equal(getattr(state, part).params, getattr(switched, part).params)
        same_opt = checkpoints.params_equal(getattr(state, part).opt_state, getattr(switched, part).opt_state)
        assert same_opt == (mode == "restore")
    # the target critics restart from the critics (PEX's IQL_online), or are kept as pre-trained
    assert checkpoints.params_equal(switched.target_critic_params, state.critic.params)
    assert not checkpoints.params_equal(state.target_critic_params, state.critic.params)  # the case under test
    kept = iql.switch_to_online(state, dataclasses.replace(SMALL, switch_target="keep"), mode)
    assert checkpoints.params_equal(kept.target_critic_params, state.target_critic_params)
    learners.update_many(iql.LEARNER, switched, tiny_batch(0, 64), jax.random.PRNGKey(1), SMALL, 2)  # it trains on


def test_method_iql_follows_pex_codes_settings():
    run = build_run_config("iql", "Hopper-v5", "data.hdf5", preset="cpu")
    assert isinstance(run.offline, iql.IQLConfig) and run.offline.num_critics == 2
    assert (run.offline.expectile, run.offline.advantage_temperature, run.offline.max_weight) == (0.9, 10.0, 100.0)
    assert run.offline.actor_lr == run.online.actor_lr == 3e-4
    assert run.offline.actor_lr_decay_steps == run.offline_steps and run.online.actor_lr_decay_steps == 0
    assert run.offline.reward_normalization == run.online.reward_normalization == "none"
    assert (run.online.advantage_value, run.online.critic_target_value, run.online.clip_sample) == (
        "before_step",
        "before_step",
        False,
    )
    assert run.online.switch_target == "critic" and run.switch_optimizers == "reset"
    assert run.offline_ratio == 0.5 and run.online_buffer == "empty" and run.random_steps == 0
    assert run.offline.hidden_dims == build_run_config("enoto-cql", "Hopper-v5", "d", preset="cpu").offline.hidden_dims
    paper = build_run_config("iql", "Hopper-v5", "d", preset="paper")
    assert paper.offline.hidden_dims == (256, 256) and paper.learning_starts == 5000  # PEX's initial_collection_steps
    assert build_run_config("iql", "Hopper-v5", "d", preset="smoke").learning_starts == 100  # smoke runs still update
    assert (
        build_run_config("iql", "Hopper-v5", "d", preset="paper", overrides={"learning_starts": "300"}).learning_starts
        == 300
    )
    assert run_config_from_json(run.to_json()) == run


def test_finetune_refuses_a_checkpoint_of_another_learner(tmp_path, hopper_file):
    run = build_run_config("iql", "Hopper-v5", str(hopper_file), preset="smoke")
    ckpt = checkpoints.save(
        tmp_path / "iql.ckpt",
        iql.create_agent(jax.random.PRNGKey(0), 11, 3, run.offline),
        run.offline,
        {"phase": "offline", "step": 0},
    )  # what `enoto pretrain --method iql` writes
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "enoto.cli",
            "finetune",
            "--checkpoint",
            str(ckpt),
            "--method",
            "enoto-cql",
            "--env",
            "Hopper-v5",
            "--out",
            str(tmp_path / "ft"),
            "--preset",
            "smoke",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 2 and "holds the iql learner" in proc.stderr and "Traceback" not in proc.stderr
