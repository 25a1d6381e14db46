import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from enoto.agents import learner as learners
from enoto.agents import sacn
from enoto.bench import synthetic_data
from enoto.ensemble import exploration
from enoto.errors import EnotoError
from enoto.run import checkpoints
from enoto.run.experiment import switch_to_online

SMALL = sacn.SACNConfig(num_critics=4, hidden_dims=(32, 32), batch_size=64, cql_num_samples=4)


def _agent(config=SMALL, seed=0):
    return sacn.create_agent(jax.random.PRNGKey(seed), 5, 2, config)


def _batch(seed=0, n=64):
    return {k: jnp.asarray(v) for k, v in synthetic_data(n, 5, 2, seed).items()}


def test_conservative_penalty_is_larger_for_out_of_distribution_actions():
    n, b, a = 3, 8, 2
    low, high = jnp.zeros((n, b)), jnp.full((n, b), 5.0)
    zeros_k = jnp.zeros((n, 4, b))
    logp = jnp.zeros((4, b))
    # Critic that rates the dataset action highly vs. one that rates the sampled (OOD) actions highly.
    in_dist = sacn.conservative_penalty(high, zeros_k, zeros_k, logp, zeros_k, logp, a)
    ood = sacn.conservative_penalty(low, zeros_k + 5.0, zeros_k + 5.0, logp, zeros_k + 5.0, logp, a)
    assert np.all(np.asarray(ood) > np.asarray(in_dist))


def test_cql_training_pushes_dataset_q_above_random_action_q():
    data = _batch(0, 512)
    data["actions"] = jnp.full_like(data["actions"], 0.5)  # a narrow behaviour policy: uniform actions are OOD
    gaps = {}
    for beta in (0.0, 5.0):
        cfg = dataclasses.replace(SMALL, conservative_weight=beta, critic_lr=1e-3)
        state, _ = learners.update_many(sacn.LEARNER, _agent(cfg), data, jax.random.PRNGKey(1), cfg, 150)
        q_data = state.critic.apply_fn(state.critic.params, data["observations"], data["actions"]).mean()
        rand = jax.random.uniform(jax.random.PRNGKey(2), data["actions"].shape, minval=-1, maxval=1)
        q_rand = state.critic.apply_fn(state.critic.params, data["observations"], rand).mean()
        gaps[beta] = float(q_data - q_rand)
    assert gaps[5.0] > 0 and gaps[5.0] > gaps[0.0]


@pytest.mark.parametrize(
    "beta,rule,weighting", [(0.0, "weighted_min_pair", "sample"), (5.0, "min", "none"), (0.0, "rem", "batch")]
)
def test_parameters_change_on_update(beta, rule, weighting):
    cfg = dataclasses.replace(SMALL, conservative_weight=beta, target_rule=rule, sunrise_weighting=weighting)
    state = _agent(cfg)
    new, info = sacn.update_jit(state, _batch(), jax.random.PRNGKey(0), cfg)
    assert bool(info["finite"]) and int(new.step) == 1
    for old_tree, new_tree in (
        (state.actor.params, new.actor.params),
        (state.critic.params, new.critic.params),
        (state.temperature.params, new.temperature.params),
        (state.target_critic_params, new.target_critic_params),
    ):
        assert not checkpoints.params_equal(old_tree, new_tree)
    if weighting == "none":
        assert float(info["sunrise_weight"]) == 1.0
    else:
        assert 0.5 <= float(info["sunrise_weight"]) <= 1.0


def test_soft_target_update_follows_tau():
    state = _agent()
    new, _ = sacn.update_jit(state, _batch(), jax.random.PRNGKey(0), SMALL)
    expected = jax.tree_util.tree_map(
        lambda p, t: SMALL.tau * p + (1 - SMALL.tau) * t, new.critic.params, state.target_critic_params
    )
    for a, b in zip(jax.tree_util.tree_leaves(expected), jax.tree_util.tree_leaves(new.target_critic_params)):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_acting_and_evaluation_leave_parameters_unchanged(tmp_path):
    import gymnasium as gym

    from enoto.run.evaluation import evaluate

    cfg = dataclasses.replace(SMALL, exploration="ucb")
    env = gym.make("Hopper-v5")
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, cfg)
    before = jax.device_get(state)
    evaluate(state, env, 1, seed=0, env_id="Hopper-v5")
    obs, _ = env.reset(seed=0)
    a = sacn.explore_action(state, obs, jax.random.PRNGKey(0), cfg)
    assert a.shape == (3,) and np.all(np.abs(a) <= 1)
    assert checkpoints.params_equal(before, jax.device_get(state))


def test_evaluation_action_is_deterministic_and_ucb_is_not_used():
    state = _agent()
    obs = jnp.ones((5,))
    a1, a2 = sacn.eval_action(state, obs), sacn.eval_action(state, obs)
    np.testing.assert_array_equal(a1, a2)
    mean, _ = state.actor.apply_fn(state.actor.params, obs)
    np.testing.assert_array_equal(a1, jnp.tanh(mean))


def test_same_seed_gives_same_updates():
    cfg = SMALL
    data = _batch(0, 256)
    a, ia = learners.update_many(sacn.LEARNER, _agent(cfg, 7), data, jax.random.PRNGKey(3), cfg, 5)
    b, ib = learners.update_many(sacn.LEARNER, _agent(cfg, 7), data, jax.random.PRNGKey(3), cfg, 5)
    assert checkpoints.params_equal(a, b) and float(ia["critic_loss"]) == float(ib["critic_loss"])


def test_a_checkpoint_loaded_with_another_config_trains_at_that_configs_rates(tmp_path):
    """A resumed run loads its checkpoints with its own config (experiment._load_each): the
    optimisers are not saved, so they must come from the config given, not the stored one."""
    fast = dataclasses.replace(SMALL, actor_lr=0.05, critic_lr=0.02)
    path = checkpoints.save(tmp_path / "a.ckpt", _agent(fast), SMALL, {"step": 0})  # fast's networks, SMALL's config
    loaded, loaded_cfg, _ = checkpoints.load(path, config=fast)
    assert loaded_cfg == fast
    want, _ = sacn.update_jit(_agent(fast), _batch(1), jax.random.PRNGKey(9), fast)
    got, _ = sacn.update_jit(loaded, _batch(1), jax.random.PRNGKey(9), fast)
    assert checkpoints.params_equal(got, want)
    stored, _ = sacn.update_jit(checkpoints.load(path)[0], _batch(1), jax.random.PRNGKey(9), fast)
    assert not checkpoints.params_equal(stored, want)  # the stored config's rates: what the option is for
    with pytest.raises(EnotoError, match="shapes|does not fit"):
        checkpoints.load(path, config=dataclasses.replace(SMALL, hidden_dims=(16, 16)))


def test_switch_keeps_pretrained_networks_and_drops_the_penalty():
    offline = dataclasses.replace(SMALL, conservative_weight=5.0, target_rule="min")
    online = dataclasses.replace(SMALL, target_rule="weighted_min_pair", sunrise_weighting="sample", exploration="ucb")
    state, _ = learners.update_many(sacn.LEARNER, _agent(offline), _batch(0, 256), jax.random.PRNGKey(0), offline, 3)
    switched = switch_to_online(state, online)
    for name in ("actor", "critic", "temperature"):
        assert checkpoints.params_equal(getattr(state, name).params, getattr(switched, name).params)
    assert checkpoints.params_equal(state.target_critic_params, switched.target_critic_params)
    _, info = sacn.update_jit(switched, _batch(), jax.random.PRNGKey(0), online)
    assert float(info["conservative_penalty"]) == 0.0


def test_bad_configs_are_refused():
    with pytest.raises(ValueError, match="num_critics >= 2"):
        sacn.create_agent(jax.random.PRNGKey(0), 3, 1, sacn.SACNConfig(num_critics=1, target_rule="weighted_min_pair"))
    with pytest.raises(ValueError, match="target_rule"):
        sacn.SACNConfig(target_rule="median").validate()


def test_bootstrap_masks_restrict_each_member_to_its_samples():
    q = jnp.asarray(np.random.default_rng(0).normal(size=(3, 4)), jnp.float32)
    y, w = jnp.zeros(4), jnp.ones(4)
    masks = jnp.asarray([[1, 0, 0], [1, 1, 0], [0, 0, 1], [1, 0, 1]], jnp.float32)  # (B, N)
    brute = sum(float(np.mean([masks[b, i] * float(q[i, b]) ** 2 for b in range(4)])) for i in range(3))
    np.testing.assert_allclose(sacn.td_loss(q, y, w, masks), brute, rtol=1e-5)
    # a member whose samples are all masked out gets no gradient from the TD loss
    g = jax.grad(lambda qq: sacn.td_loss(qq, y, w, masks.at[:, 1].set(0.0)))(q)
    assert np.all(np.asarray(g[1]) == 0) and np.any(np.asarray(g[0]) != 0)


@pytest.mark.parametrize("mode", ["bootstrapped-dqn", "oac", "ucb", "none"])
def test_every_exploration_acts_inside_the_action_space(mode):
    cfg = dataclasses.replace(SMALL, exploration=mode)
    state = _agent(cfg)
    for head in range(cfg.num_critics):
        a = sacn.explore_action(state, np.ones(5, np.float32), jax.random.PRNGKey(head), cfg, head)
        assert a.shape == (2,) and np.all(np.abs(a) <= 1)


def test_bootstrapped_dqn_acts_with_the_argmax_of_its_head():
    cfg = dataclasses.replace(SMALL, exploration="bootstrapped-dqn", num_candidates=6)
    state = _agent(cfg)
    obs, key = jnp.ones(5), jax.random.PRNGKey(4)
    mean, log_std = state.actor.apply_fn(state.actor.params, obs)
    from enoto.ensemble.networks import tanh_gaussian_sample

    cands, _ = tanh_gaussian_sample(key, jnp.broadcast_to(mean, (6, 2)), jnp.broadcast_to(log_std, (6, 2)))
    q = state.critic.apply_fn(state.critic.params, jnp.broadcast_to(obs, (6, 5)), cands)  # (N, K)
    for head in range(cfg.num_critics):
        np.testing.assert_allclose(
            exploration.head_action(state.actor, state.critic, obs, key, 6, jnp.asarray(head)),
            cands[int(jnp.argmax(q[head]))],
        )


def test_oac_moves_the_mean_along_the_upper_bound_gradient():
    cfg = dataclasses.replace(SMALL, exploration="oac")
    state = _agent(cfg)
    obs = jnp.ones(5)
    mean, log_std = state.actor.apply_fn(state.actor.params, obs)

    def q_ub(u):
        q = state.critic.apply_fn(state.critic.params, obs[None], jnp.tanh(u)[None])[:, 0]
        return jnp.mean(q) + cfg.oac_beta_ub * jnp.std(q)

    from enoto.ensemble import exploration

    shifted = exploration.oac_shift(mean, log_std, jax.grad(q_ub)(mean), cfg.oac_delta)
    assert float(q_ub(shifted)) > float(q_ub(mean))


def test_format1_checkpoints_written_before_a_field_rename_still_load(tmp_path):
    import json

    import flax.serialization

    path = checkpoints.save(tmp_path / "old.ckpt", _agent(), SMALL, {"step": 0})
    payload = flax.serialization.msgpack_restore(path.read_bytes())
    meta = json.loads(payload["meta"])
    meta["config"]["ucb_num_candidates"] = meta["config"].pop("num_candidates")
    meta["format"] = "enoto-checkpoint-v1"  # the rename is format 1's
    payload["meta"] = json.dumps(meta)
    path.write_bytes(flax.serialization.msgpack_serialize(payload))
    assert checkpoints.load(path)[1] == SMALL
    meta["config"]["no_such_field"] = 1
    payload["meta"] = json.dumps(meta)
    path.write_bytes(flax.serialization.msgpack_serialize(payload))
    with pytest.raises(Exception, match="unknown learner setting"):
        checkpoints.load(path)
