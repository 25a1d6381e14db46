"""AWAC against its definition (docs/algorithms.md, "AWAC"): E2O's d3rlpy 1.x fork's update by
default, d3rlpy 2.8.1's and rlkit's as options, through the learner interface, the switch,
checkpoints and the methods."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import tiny_batch

from enoto.agents import awac
from enoto.agents import learner as learners
from enoto.ensemble.networks import gaussian_log_prob, tanh_gaussian_log_prob
from enoto.errors import EnotoError
from enoto.run import checkpoints, methods
from enoto.run.methods import build_run_config, run_config_from_json

SMALL = awac.AWACConfig(hidden_dims=(16, 16), batch_size=8)
WIDE = dataclasses.replace(SMALL, log_std_min=-1.0, log_std_max=1.0)
"""σ = 1 at the start, so that the tanh of the target and the clip of V's actions both matter."""
D3RLPY2 = dataclasses.replace(WIDE, policy_distribution="gaussian", backup="soft")
RLKIT = dataclasses.replace(
    D3RLPY2, backup="plain", actor_loss_reduction="mean", clip_value_actions=False, awac_lambda=2.0
)


def _agent(config=SMALL, seed=0):
    return awac.create_agent(jax.random.PRNGKey(seed), 5, 2, config)


def _np(x):
    return np.asarray(x, np.float64)


def test_weights_are_batch_size_times_a_softmax_and_the_loss_sums_or_averages():
    adv = jnp.asarray([0.0, 2.0, -2.0])
    w = _np(awac.awac_weights(adv, 2.0))
    e = np.exp([0.0, 1.0, -1.0])
    np.testing.assert_allclose(w, 3 * e / e.sum(), rtol=1e-6)
    logp = jnp.asarray([-1.0, -2.0, 0.5])
    total = -float(np.sum(w * _np(logp)))
    assert float(awac.awac_actor_loss(logp, jnp.asarray(w), "sum")) == pytest.approx(total, rel=1e-6)
    assert float(awac.awac_actor_loss(logp, jnp.asarray(w), "mean")) == pytest.approx(total / 3, rel=1e-6)


def test_pre_tanh_mean_is_the_mean_before_its_tanh():
    state, obs = _agent(), tiny_batch()["observations"]
    mean, log_std = state.actor.apply_fn(state.actor.params, obs)
    raw, raw_log_std = awac.pre_tanh_mean(state.actor, state.actor.params, obs)
    np.testing.assert_allclose(jnp.tanh(raw), mean, rtol=1e-6)
    np.testing.assert_array_equal(raw_log_std, log_std)
    assert not np.allclose(raw, mean)


def _expected_losses(state, new, batch, key, config):
    """The critic and actor losses and mean V of one update computed here in float64."""
    k_next, k_value = jax.random.split(key)
    obs, act, nxt = batch["observations"], batch["actions"], batch["next_observations"]
    m, ls = map(_np, state.actor.apply_fn(state.actor.params, nxt))
    eps = _np(jax.random.normal(k_next, m.shape))
    if config.backup in ("soft", "squashed"):  # a' = tanh(u), u = m(s') + σ ε, log π̃ with the tanh's Jacobian
        u = np.arctanh(m) + np.exp(ls) * eps
        a_next = np.tanh(u)
        log_pi = np.sum(-0.5 * eps**2 - ls - 0.5 * math.log(2 * math.pi) - np.log(1 - np.tanh(u) ** 2), axis=-1)
        log_pi = log_pi if config.backup == "soft" else 0.0
    else:
        a_next, log_pi = m + np.exp(ls) * eps, 0.0
    q_next = np.min(_np(state.critic.apply_fn(state.target_critic_params, nxt, jnp.asarray(a_next, jnp.float32))), 0)
    y = _np(batch["rewards"]) + config.reward_shift + 0.99 * (1 - _np(batch["terminals"])) * (q_next - log_pi)
    q = _np(state.critic.apply_fn(state.critic.params, obs, act))
    critic = np.sum(np.mean((q - y) ** 2, axis=1))
    m, ls = map(_np, state.actor.apply_fn(state.actor.params, obs))
    eps_v = _np(jax.random.normal(k_value, (1, *m.shape))[0])
    if config.policy_distribution == "tanh_gaussian":  # a_j = tanh(m(s) + σ ε); log π at atanh(clip(a))
        a_v = np.tanh(np.arctanh(m) + np.exp(ls) * eps_v)
        a = np.clip(_np(act), -1 + 1e-6, 1 - 1e-6)
        z = (np.arctanh(a) - np.arctanh(m)) / np.exp(ls)
        log_prob = np.sum(-0.5 * z**2 - ls - 0.5 * math.log(2 * math.pi) - np.log(1 - a**2), axis=-1)
    else:
        a_v = m + np.exp(ls) * eps_v
        a_v = np.clip(a_v, -1, 1) if config.clip_value_actions else a_v
        log_prob = _np(gaussian_log_prob(act, jnp.asarray(m), jnp.asarray(ls)))
    v = np.min(_np(new.critic.apply_fn(new.critic.params, obs, jnp.asarray(a_v, jnp.float32))), axis=0)
    adv = np.min(_np(new.critic.apply_fn(new.critic.params, obs, act)), axis=0) - v
    w = len(adv) * np.exp(adv / config.awac_lambda) / np.exp(adv / config.awac_lambda).sum()
    weighted = -w * log_prob
    return critic, (weighted.sum() if config.actor_loss_reduction == "sum" else weighted.mean()), v.mean()


@pytest.mark.parametrize(
    "config",
    [WIDE, D3RLPY2, dataclasses.replace(WIDE, reward_shift=-1.0), RLKIT],
    ids=["e2o", "d3rlpy2", "reward-shift", "rlkit"],
)
def test_one_update_computes_the_critic_and_actor_losses_by_definition(config):
    """E2O's fork's: the target on a squashed sample without an entropy term, V from squashed
    samples, log π of the tanh Gaussian, the loss summed over the batch; d3rlpy 2.x's: the target
    at temperature 1, the Gaussian around tanh m, V's actions clipped to [−1, 1]; rlkit's: plain
    target, no clip, the mean."""
    state, batch = _agent(config), tiny_batch()
    key = jax.random.PRNGKey(3)
    new, info = awac.update(state, batch, key, config)
    critic, actor, value = _expected_losses(state, new, batch, key, config)
    assert float(info["critic_loss"]) == pytest.approx(critic, rel=1e-4)
    assert float(info["value"]) == pytest.approx(value, rel=1e-4)
    assert float(info["actor_loss"]) == pytest.approx(actor, rel=1e-4)
    assert not checkpoints.params_equal(state.actor.params, new.actor.params)
    assert not checkpoints.params_equal(state.target_critic_params, new.target_critic_params)


def test_the_tanh_gaussian_explores_with_squashed_samples_and_the_gaussian_with_clipped_ones():
    obs, key = tiny_batch()["observations"], jax.random.PRNGKey(5)
    for config in (WIDE, D3RLPY2):
        state = _agent(config)
        m, ls = map(_np, state.actor.apply_fn(state.actor.params, obs))
        eps = _np(jax.random.normal(key, m.shape))
        expected = np.tanh(np.arctanh(m) + np.exp(ls) * eps) if config is WIDE else np.clip(m + np.exp(ls) * eps, -1, 1)
        np.testing.assert_allclose(_np(awac.explore(state, obs, key, None, config)), expected, rtol=1e-4, atol=1e-6)


def test_the_tanh_gaussian_actor_loss_differentiates_through_the_pre_tanh_mean():
    """The gradient through the captured pre-tanh mean equals the one through atanh of the mean."""
    state, batch = _agent(WIDE), tiny_batch()
    obs, act = batch["observations"], batch["actions"]
    w = jnp.linspace(0.5, 1.5, obs.shape[0])

    def via_capture(params):
        return awac.awac_actor_loss(awac.actor_log_prob(state.actor, params, obs, act, WIDE), w)

    def via_arctanh(params):
        m, ls = state.actor.apply_fn(params, obs)
        return awac.awac_actor_loss(tanh_gaussian_log_prob(act, jnp.arctanh(m), ls), w)

    g1, g2 = jax.grad(via_capture)(state.actor.params), jax.grad(via_arctanh)(state.actor.params)
    for a, b in zip(jax.tree_util.tree_leaves(g1), jax.tree_util.tree_leaves(g2)):
        np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-5)
    assert all(float(jnp.abs(g).max()) > 0 for g in jax.tree_util.tree_leaves(g1))  # log σ's p included


def test_a_checkpoint_fixes_the_policy_distribution_of_its_fine_tuning():
    """A d3rlpy-2.x (Gaussian) AWAC pre-training is fine-tuned as the Gaussian it was made with."""
    origin = {
        "learner": "awac",
        "config": dataclasses.asdict(dataclasses.replace(SMALL, policy_distribution="gaussian")),
    }
    assert methods.checkpoint_settings(origin, "awac")["policy_distribution"] == "gaussian"
    run = build_run_config("awac", "Hopper-v5", "d", preset="smoke")
    with pytest.raises(EnotoError, match="policy_distribution"):
        dataclasses.replace(run, online=dataclasses.replace(run.online, policy_distribution="gaussian")).validate()


def test_log_std_starts_at_the_middle_of_its_sigmoid_range():
    _, log_std = _agent().actor.apply_fn(_agent().actor.params, jnp.zeros((1, 5)))
    np.testing.assert_allclose(log_std, -3.0)


def test_a_config_reads_back_as_itself():
    assert learners.config_from_dict(dataclasses.asdict(SMALL), learner="awac") == SMALL


@pytest.mark.parametrize("mode", ["restore", "reset"])
def test_switch_keeps_the_networks_and_restores_or_resets_the_optimisers(mode):
    state, _ = learners.update_many(awac.LEARNER, _agent(), tiny_batch(0, 64), jax.random.PRNGKey(0), SMALL, 3)
    switched = awac.switch_to_online(state, SMALL, mode)
    for part in ("actor", "critic"):
        assert checkpoints.params_equal(getattr(state, part).params, getattr(switched, part).params)
        assert checkpoints.params_equal(getattr(state, part).opt_state, getattr(switched, part).opt_state) == (
            mode == "restore"
        )


def test_checkpoint_round_trip_is_bit_exact(tmp_path):
    config = dataclasses.replace(SMALL, actor_hidden_dims=(8, 8, 8))
    state, _ = learners.update_many(awac.LEARNER, _agent(config), tiny_batch(0, 64), jax.random.PRNGKey(0), config, 2)
    loaded, loaded_config, meta = checkpoints.load(checkpoints.save(tmp_path / "awac.ckpt", state, config, {"step": 2}))
    assert loaded_config == config and meta["learner"] == "awac" and checkpoints.params_equal(state, loaded)


def test_method_awac_follows_the_paper_table_and_the_e2o_fork():
    run = build_run_config("awac", "Hopper-v5", "data.hdf5", preset="cpu")
    assert isinstance(run.online, awac.AWACConfig)
    off = run.offline
    assert (off.num_critics, off.batch_size, off.actor_lr, off.critic_lr) == (2, 1024, 3e-4, 3e-4)
    assert (off.awac_lambda, off.actor_weight_decay, off.num_value_samples) == (1.0, 1e-4, 1)
    forms = (run.online.policy_distribution, run.online.backup, run.online.actor_loss_reduction)
    assert forms == ("tanh_gaussian", "squashed", "sum")
    loop = (run.online_buffer, run.buffer_capacity, run.random_steps, run.switch_optimizers)
    assert loop == ("offline", 1_000_000, 0, "restore")
    assert run.offline.reward_shift == run.online.reward_shift == 0.0
    paper = build_run_config("awac", "Hopper-v5", "d", preset="paper").online
    assert paper.hidden_dims == (256,) * 4 and paper.actor_hidden_dims is None
    maze = build_run_config("awac", "AntMaze_UMaze-v5", "d", preset="cpu")
    assert maze.offline.reward_shift == maze.online.reward_shift == -1.0
    assert run_config_from_json(run.to_json()) == run
