"""LAPO against its definition: V's λ-mix, the advantage weights, the CVAE loss by hand, the data
statistics and reward scales from the dataset, both official updates (branch main offline, branch
finetune online, the latter by hand), the running reward range of the online replay, acting
(deterministic through either decoder, and UCB over decoded candidates), the switch and
checkpoints, configs written before ``losses``, and the two methods' settings."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import tiny_batch

from enoto.agents import lapo
from enoto.agents import learner as learners
from enoto.data import Dataset
from enoto.ensemble import exploration, targets
from enoto.run import checkpoints, migration
from enoto.run.methods import build_run_config

SMALL = lapo.LAPOConfig(hidden_dims=(16, 16), batch_size=8, num_critics=3, losses="main")
FINETUNE = dataclasses.replace(SMALL, losses="finetune")
UPDATE = jax.jit(lapo.update, static_argnames="config")
"""LAPO's update, jitted as the loops call it (an eager call compiles every operation on its own)."""


def _dataset(rewards):
    n = len(rewards)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n, 5)).astype(np.float32) * 3 + 1
    return Dataset(
        observations=obs,
        actions=rng.uniform(-1, 1, (n, 2)).astype(np.float32),
        rewards=np.asarray(rewards, np.float32),
        next_observations=obs,
        terminals=np.zeros(n, np.float32),
        timeouts=np.zeros(n, bool),
        episode_ids=np.zeros(n, np.int64),
        episode_returns=np.asarray([float(np.sum(rewards))]),
        episode_lengths=np.asarray([n]),
    )


def test_the_value_target_is_the_lambda_mix_of_the_rule_and_the_max():
    q = jnp.asarray([[1.0, 5.0], [3.0, 2.0], [2.0, 4.0]])  # (N, B)
    np.testing.assert_allclose(
        lapo.value_target(q, 0.7, "min"), 0.7 * np.array([1.0, 2.0]) + 0.3 * np.array([3.0, 5.0])
    )
    np.testing.assert_allclose(lapo.value_target(q, 1.0, "min"), [1.0, 2.0])
    wmp = np.asarray(targets.weighted_min_pair(q))
    np.testing.assert_allclose(
        lapo.value_target(q, 0.5, "weighted_min_pair"), 0.5 * wmp + 0.5 * np.array([3.0, 5.0]), rtol=1e-6
    )


def test_advantage_weights_and_the_cvae_loss_by_hand():
    np.testing.assert_allclose(lapo.advantage_weights(jnp.asarray([1.0, -1.0, 0.0]), 0.9), [0.9, 0.1, 0.1], rtol=1e-6)
    rec, act = jnp.asarray([[1.0, 0.0]]), jnp.asarray([[0.0, 2.0]])
    mean, log_var = jnp.asarray([[0.5, 0.0]]), jnp.asarray([[0.0, np.log(2.0)]])
    kl = 0.5 * (0.25 + 0.0) + 0.5 * (2.0 - 1.0 - np.log(2.0))  # ½ Σ (μ² + σ² − 1 − log σ²)
    expected = 0.9 * ((1.0 + 4.0) + 0.3 * kl)
    assert float(lapo.cvae_loss(rec, act, mean, log_var, jnp.asarray([0.9]), 0.3)) == pytest.approx(expected, rel=1e-5)


def test_rewards_are_divided_by_the_largest_reward_as_the_official_script_does():
    data = _dataset([0.5, -8.0, 2.0, 4.0])  # |min r| > max r: r / max r and r / max |r| differ
    official = lapo.prepare(SMALL, data)
    assert official.reward_normalization == "max_r" and official.reward_scale == pytest.approx(0.25)
    assert official.value_clip == pytest.approx((-2.0 / 0.01, 1.0 / 0.01))
    assert lapo.prepare(dataclasses.replace(SMALL, reward_normalization="max"), data).reward_scale == pytest.approx(
        1 / 8
    )
    no_positive = lapo.prepare(SMALL, _dataset([-1.0, -4.0]))  # r / max r would flip every sign: r / max |r|
    assert (
        no_positive.reward_scale == pytest.approx(0.25) and lapo.prepare(SMALL, _dataset([0.0, 0.0])).reward_scale > 0
    )


def test_prepare_scales_rewards_clips_v_and_sets_the_z_scoring_from_the_dataset():
    data = _dataset([0.5, -1.0, 2.0, 4.0])
    cfg = lapo.prepare(SMALL, data)
    assert cfg.reward_scale == pytest.approx(0.25)
    assert cfg.value_clip == pytest.approx((-0.25 / 0.01, 1.0 / 0.01))  # [r_min, r_max] · scale / (1 − γ)
    np.testing.assert_allclose(cfg.observation_mean, data.observations.mean(0), rtol=1e-5)
    np.testing.assert_allclose(cfg.observation_std, data.observations.std(0) + 1e-6, rtol=1e-5)
    ant = lapo.prepare(dataclasses.replace(SMALL, reward_normalization="antmaze"), _dataset([0.0, 1.0]))
    assert ant.reward_scale == 100.0 and ant.value_clip == (0.0, 100.0)
    state = lapo.create_agent(jax.random.PRNGKey(0), 5, 2, cfg)
    np.testing.assert_allclose(state.stats["action_std"], cfg.action_std)


@pytest.mark.parametrize("losses", ["main", "finetune"])
def test_an_update_changes_every_network_and_moves_each_target_by_tau(losses):
    cfg = dataclasses.replace(SMALL, losses=losses)
    state = lapo.create_agent(jax.random.PRNGKey(0), 5, 2, cfg)
    new, info = UPDATE(state, tiny_batch(), jax.random.PRNGKey(1), cfg)
    assert bool(info["finite"])
    for net, target in (
        ("actor", "target_actor_params"),
        ("critic", "target_critic_params"),
        ("value", "target_value_params"),
        ("vae", "target_vae_params"),
    ):
        assert not checkpoints.params_equal(getattr(new, net).params, getattr(state, net).params)
        for t_new, t_old, p in zip(
            *(
                jax.tree_util.tree_leaves(x)
                for x in (getattr(new, target), getattr(state, target), getattr(new, net).params)
            )
        ):
            np.testing.assert_allclose(t_new, cfg.tau * p + (1 - cfg.tau) * t_old, rtol=1e-5, atol=1e-7)


def test_acting_decodes_the_latent_policy_and_ucb_picks_the_best_decoded_candidate():
    cfg = dataclasses.replace(lapo.prepare(SMALL, _dataset([1.0, 2.0, 3.0])), exploration="ucb", num_candidates=6)
    state = lapo.create_agent(jax.random.PRNGKey(0), 5, 2, cfg)
    obs = jnp.ones(5)
    norm = (obs - state.stats["observation_mean"]) / state.stats["observation_std"]
    z = 2.0 * jnp.tanh(state.actor.apply_fn(state.actor.params, norm))
    decoded = state.vae.apply_fn(state.target_vae_params, norm, z, method=lapo.CVAE.decode)
    expected = np.clip(decoded * state.stats["action_std"] + state.stats["action_mean"], -1, 1)
    np.testing.assert_allclose(lapo.eval_action(state, obs), expected, rtol=1e-5)
    lambda_decides = 0  # draws where mean + λ std picks another candidate than the mean alone
    for seed in range(8):
        key = jax.random.PRNGKey(seed)
        z_k = jnp.broadcast_to(z, (6, z.shape[-1])) + cfg.latent_noise * jax.random.normal(key, (6, z.shape[-1]))
        cands = state.vae.apply_fn(
            state.target_vae_params, jnp.broadcast_to(norm, (6, 5)), z_k, method=lapo.CVAE.decode
        )
        q = state.critic.apply_fn(state.critic.params, jnp.broadcast_to(norm, (6, 5)), cands)  # (N, K)
        pick = int(jnp.argmax(exploration.ucb_scores(q, cfg.ucb_lambda, 1)))
        lambda_decides += pick != int(jnp.argmax(jnp.mean(q, axis=0)))
        np.testing.assert_allclose(
            lapo.explore(state, obs, key, jnp.asarray(0), cfg),
            np.clip(cands[pick] * state.stats["action_std"] + state.stats["action_mean"], -1, 1),
            rtol=1e-5,
        )
    assert lambda_decides >= 2  # so that acting with λ = 0 fails


def test_switch_and_checkpoint_keep_every_network_and_the_statistics(tmp_path):
    cfg = lapo.prepare(SMALL, _dataset([1.0, 2.0, 3.0]))
    state, _ = UPDATE(lapo.create_agent(jax.random.PRNGKey(0), 5, 2, cfg), tiny_batch(), jax.random.PRNGKey(1), cfg)
    online = lapo.switch_to_online(state, dataclasses.replace(cfg, exploration="ucb"), "restore")
    assert checkpoints.params_equal(online, state)
    path = checkpoints.save(tmp_path / "lapo.ckpt", online, cfg, {"phase": "online", "step": 1})
    loaded, config, meta = checkpoints.load(path)
    assert meta["learner"] == "lapo" and config == cfg and checkpoints.params_equal(loaded, online)
    np.testing.assert_array_equal(lapo.eval_action(loaded, jnp.ones(5)), lapo.eval_action(online, jnp.ones(5)))


def test_the_methods_follow_the_official_script_and_the_paper():
    run = build_run_config("lapo", "Hopper-v5", "d.hdf5", preset="paper")
    cfg = run.offline
    assert (cfg.num_critics, cfg.actor_lr, cfg.critic_lr, cfg.vae_lr, cfg.batch_size) == (2, 2e-4, 2e-4, 2e-4, 512)
    assert (cfg.expectile, cfg.kl_weight, cfg.value_lambda, cfg.max_latent, cfg.hidden_dims) == (
        0.9,
        1.0,
        1.0,
        2.0,
        (256,) * 3,
    )
    assert run.online_buffer == "offline" and run.online.exploration == "none"
    assert (run.offline.losses, run.online.losses, run.online.reward_normalization) == ("main", "finetune", "max_r")
    assert (run.learning_starts, run.random_steps) == (
        0,
        0,
    )  # the fine-tuning script: one update per step from the first
    enoto = build_run_config("enoto-lapo", "Hopper-v5", "d.hdf5", preset="paper")
    assert enoto.offline.num_critics == enoto.online.num_critics == 10 and enoto.offline.target_rule == "min"
    assert (enoto.online.target_rule, enoto.online.sunrise_weighting, enoto.online.exploration) == (
        "weighted_min_pair",
        "sample",
        "ucb",
    )
    assert enoto.online_buffer == "offline" and (enoto.offline.losses, enoto.online.losses) == ("main", "finetune")
    assert enoto.learning_starts == 0


def _targets_apart(state, key):
    """``state`` with every target network moved off its online network (as a pre-trained state's are)."""

    def shift(tree, k):
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        keys = jax.random.split(k, len(leaves))
        return jax.tree_util.tree_unflatten(
            treedef, [x + 0.1 * jax.random.normal(kk, x.shape) for x, kk in zip(leaves, keys)]
        )

    ks = jax.random.split(key, 4)
    return state.replace(
        target_actor_params=shift(state.target_actor_params, ks[0]),
        target_critic_params=shift(state.target_critic_params, ks[1]),
        target_value_params=shift(state.target_value_params, ks[2]),
        target_vae_params=shift(state.target_vae_params, ks[3]),
    )


def test_the_finetune_update_computes_the_fine_tuning_branchs_losses_by_hand():
    cfg = dataclasses.replace(FINETUNE, value_clip=(-0.2, 0.2), reward_scale=0.5)
    state = _targets_apart(lapo.create_agent(jax.random.PRNGKey(0), 5, 2, cfg), jax.random.PRNGKey(9))
    batch, key = tiny_batch(size=64), jax.random.PRNGKey(7)
    new, info = UPDATE(state, batch, key, cfg)
    k_value, k_data, k_policy, k_vae, _, _ = jax.random.split(key, 6)
    obs, next_obs, act = (
        batch["observations"],
        batch["next_observations"],
        batch["actions"],
    )  # the z-scoring is 0 / 1 here
    V = lambda p, x: state.value.apply_fn(p, x)  # noqa: E731
    Q = lambda p, x, a: state.critic.apply_fn(p, x, a)  # noqa: E731
    D = lambda p, x, z: state.vae.apply_fn(p, x, z, method=lapo.CVAE.decode)  # noqa: E731
    pi = lambda p, x: 2.0 * jnp.tanh(state.actor.apply_fn(p, x))  # noqa: E731

    y = 0.5 * batch["rewards"] + 0.99 * (1 - batch["terminals"]) * V(
        state.target_value_params, next_obs
    )  # the target V
    assert float(info["target_q"]) == pytest.approx(float(jnp.mean(y)), rel=1e-5)
    critic = float(jnp.sum(jnp.mean((Q(state.critic.params, obs, act) - y) ** 2, axis=1)))
    assert float(info["critic_loss"]) == pytest.approx(critic, rel=1e-5)
    eps = jnp.clip(0.2 * jax.random.normal(k_value, (64, 4)), -0.5, 0.5)
    v_target = jnp.clip(
        jnp.min(
            Q(
                state.target_critic_params,
                obs,
                D(state.target_vae_params, obs, pi(state.target_actor_params, obs) + eps),
            ),
            0,
        ),
        -0.2,
        0.2,
    )
    assert float(info["value_loss"]) == pytest.approx(
        float(jnp.mean((V(state.value.params, obs) - v_target) ** 2)), rel=1e-5
    )
    noisy = act + jnp.clip(0.1 * jax.random.normal(k_data, act.shape), -0.3, 0.3)
    advantage = jnp.min(Q(state.target_critic_params, obs, noisy), 0) - V(state.target_value_params, obs)
    assert float(info["advantage_positive"]) == pytest.approx(float(jnp.mean(advantage > 0)))
    rec, mean, log_var = state.vae.apply_fn(state.vae.params, obs, noisy, k_vae)
    vae = lapo.cvae_loss(rec, noisy, mean, log_var, jnp.where(advantage > 0, 0.9, 0.1), 1.0)
    assert float(info["vae_loss"]) == pytest.approx(float(vae), rel=1e-5)
    decoded = D(new.vae.params, obs, pi(state.actor.params, obs)) + jnp.clip(
        0.02 * jax.random.normal(k_policy, act.shape), -0.05, 0.05
    )
    actor = -float(jnp.mean(Q(new.critic.params, obs, decoded)[0]))  # the updated critic and online decoder
    assert float(info["actor_loss"]) == pytest.approx(actor, rel=1e-5)


def test_the_finetune_clip_of_v_widens_with_the_replays_reward_range_but_not_on_antmaze():
    assert lapo.running_value_clip((-1.0, 10.0), -0.5, 0.05, 0.99) == pytest.approx((-50.0, 10.0))
    cfg = dataclasses.replace(FINETUNE, value_clip=(0.0, 1.0), reward_scale=0.5)
    state = lapo.create_agent(jax.random.PRNGKey(0), 5, 2, cfg)
    batch = {**tiny_batch(), "reward_min": jnp.full(8, -2.0), "reward_max": jnp.full(8, 4.0)}
    _, info = UPDATE(state, batch, jax.random.PRNGKey(1), cfg)
    assert (float(info["value_clip_low"]), float(info["value_clip_high"])) == pytest.approx((-100.0, 200.0))
    for fixed_cfg, fixed_batch in (
        (dataclasses.replace(cfg, reward_normalization="antmaze"), batch),
        (cfg, tiny_batch()),
    ):
        _, info = UPDATE(state, fixed_batch, jax.random.PRNGKey(1), fixed_cfg)
        assert (float(info["value_clip_low"]), float(info["value_clip_high"])) == (0.0, 1.0)


def test_the_online_replay_tracks_the_range_of_every_stored_reward_and_hands_it_to_each_batch():
    run = dataclasses.replace(build_run_config("lapo", "Hopper-v5", "d.hdf5", preset="smoke"), buffer_capacity=64)
    arrays, rng = _dataset([0.5, -1.0, 2.0]).transitions(), np.random.default_rng(0)
    online = lapo.make_replay(run.online, run, 5, 2, arrays, rng)
    batch, _ = online.sample(4)
    assert set(batch["reward_min"]) == {-1.0} and set(batch["reward_max"]) == {2.0}  # the dataset's, in the buffer
    online.add(np.zeros(5), np.zeros(2), 7.0, np.zeros(5), False)
    assert set(online.sample(4)[0]["reward_max"]) == {7.0}
    resumed = lapo.make_replay(run.online, run, 5, 2, arrays, rng, saved=online.state_dict())
    assert (resumed.reward_min, resumed.reward_max) == (-1.0, 7.0)
    assert (
        "reward_min" not in lapo.make_replay(run.offline, run, 5, 2, arrays, rng).sample(4)[0]
    )  # main: the plain replay


def test_the_finetune_losses_act_through_the_online_decoder_and_main_through_the_target():
    state = _targets_apart(lapo.create_agent(jax.random.PRNGKey(0), 5, 2, SMALL), jax.random.PRNGKey(2))
    obs = jnp.ones(5)
    z = 2.0 * jnp.tanh(state.actor.apply_fn(state.actor.params, obs))
    via = lambda p: np.clip(state.vae.apply_fn(p, obs, z, method=lapo.CVAE.decode), -1, 1)  # noqa: E731
    np.testing.assert_allclose(lapo.eval_action(state, obs), via(state.target_vae_params), rtol=1e-5)
    online = lapo.switch_to_online(state, FINETUNE, "restore")
    assert not np.allclose(via(state.vae.params), via(state.target_vae_params))
    np.testing.assert_allclose(lapo.eval_action(online, obs), via(state.vae.params), rtol=1e-5)
    np.testing.assert_allclose(
        lapo.explore(online, obs, jax.random.PRNGKey(0), jnp.asarray(0), FINETUNE), via(state.vae.params), rtol=1e-5
    )
    ucb = dataclasses.replace(FINETUNE, exploration="ucb", ucb_candidates="prior", num_candidates=4)
    key = jax.random.PRNGKey(3)
    z_k, obs_k = jnp.clip(jax.random.normal(key, (4, 4)), -2.0, 2.0), jnp.broadcast_to(obs, (4, 5))
    cands = state.vae.apply_fn(state.vae.params, obs_k, z_k, method=lapo.CVAE.decode)
    best = cands[
        int(jnp.argmax(exploration.ucb_scores(state.critic.apply_fn(state.critic.params, obs_k, cands), 10.0, 1)))
    ]
    np.testing.assert_allclose(lapo.explore(online, obs, key, jnp.asarray(0), ucb), np.clip(best, -1, 1), rtol=1e-5)


def test_format1_configs_without_losses_keep_branch_mains_losses(tmp_path):
    saved = dataclasses.asdict(FINETUNE)
    del saved["losses"]
    assert lapo.LAPOConfig().losses == "finetune"
    old = learners.config_from_dict(migration.learner_config(saved, "lapo"), learner="lapo")
    assert old == SMALL  # main: what they computed
    state = lapo.create_agent(jax.random.PRNGKey(0), 5, 2, FINETUNE)
    loaded, _, _ = checkpoints.load(checkpoints.save(tmp_path / "ft.ckpt", state, FINETUNE))
    assert loaded.act_online_decoder and not lapo.create_agent(jax.random.PRNGKey(0), 5, 2, SMALL).act_online_decoder
