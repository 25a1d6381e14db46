"""PEX against its definition: offline it is IQL; the switch freezes the pre-trained policy and
adds a fresh one; online the frozen policy never changes, the choice between the policies is a
Boltzmann draw over their Q values, evaluation is its greedy choice; checkpoints round-trip."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import tiny_batch

from enoto.agents import iql, pex
from enoto.agents import learner as learners
from enoto.ensemble.networks import gaussian_log_prob
from enoto.run import checkpoints
from enoto.run.methods import build_run_config

OFFLINE = pex.PEXConfig(hidden_dims=(16, 16), batch_size=8)
ONLINE = dataclasses.replace(OFFLINE, expand=True)


def _pretrained(steps=3):
    state = pex.create_agent(jax.random.PRNGKey(0), 5, 2, OFFLINE)
    for i in range(steps):
        state, _ = pex.update(state, tiny_batch(i), jax.random.PRNGKey(i), OFFLINE)
    return state


def test_the_offline_phase_is_iqls_update():
    state = pex.create_agent(jax.random.PRNGKey(0), 5, 2, OFFLINE)
    ours, _ = pex.update(state, tiny_batch(), jax.random.PRNGKey(1), OFFLINE)
    plain = iql.create_agent(jax.random.PRNGKey(0), 5, 2, OFFLINE)
    theirs, _ = iql.update(plain, tiny_batch(), jax.random.PRNGKey(1), OFFLINE)
    assert checkpoints.params_equal(ours.actor.params, theirs.actor.params) and checkpoints.params_equal(
        ours.critic.params, theirs.critic.params
    )
    assert checkpoints.params_equal(ours.value.params, theirs.value.params)


def test_the_switch_freezes_the_pretrained_policy_and_adds_a_fresh_one():
    state = _pretrained()
    online = pex.switch_to_online(state, ONLINE, "reset")
    assert bool(online.expanded) and not bool(state.expanded)
    assert checkpoints.params_equal(online.frozen_actor_params, state.actor.params)
    assert not checkpoints.params_equal(online.actor.params, state.actor.params)  # π_θ starts fresh
    for name in ("critic", "value"):
        assert checkpoints.params_equal(getattr(online, name).params, getattr(state, name).params)
    assert checkpoints.params_equal(online.target_critic_params, state.target_critic_params)  # PEX loads them
    assert not checkpoints.params_equal(state.target_critic_params, state.critic.params)  # the case under test
    copied = pex.switch_to_online(state, dataclasses.replace(ONLINE, switch_target="critic"), "reset")
    assert checkpoints.params_equal(copied.target_critic_params, state.critic.params)
    assert learners.learner_for(online).name == "pex" and learners.learner_for(ONLINE).name == "pex"
    assert learners.learner_for(iql.IQLConfig()).name == "iql"  # the subclass does not capture IQL's configs


def test_online_updates_never_touch_the_frozen_policy_and_train_the_new_one():
    online = pex.switch_to_online(_pretrained(), ONLINE, "reset")
    state = online
    for i in range(3):
        state, info = jax.jit(pex.update, static_argnames="config")(
            state, tiny_batch(10 + i), jax.random.PRNGKey(i), ONLINE
        )
        share = float(info["new_policy_share"]) * 8  # the batch's count of π_θ's choices: a whole number in [0, 8]
        assert bool(info["finite"]) and round(share) in range(9) and abs(share - round(share)) < 1e-5
    assert checkpoints.params_equal(state.frozen_actor_params, online.frozen_actor_params)
    for name in ("actor", "critic", "value"):
        assert not checkpoints.params_equal(getattr(state, name).params, getattr(online, name).params)


def test_the_choice_is_a_boltzmann_draw_over_the_q_values():
    q = jnp.asarray([[0.0, 0.1], [0.3, 0.0]])  # two states, two policies
    draws = jax.vmap(lambda k: pex.choose(q, 10.0, k))(jax.random.split(jax.random.PRNGKey(0), 20_000))  # (K, 2)
    expected = np.exp(10 * np.asarray(q)) / np.exp(10 * np.asarray(q)).sum(-1, keepdims=True)  # softmax(β' q)
    freq = np.asarray(draws == 1).mean(0)
    np.testing.assert_allclose(freq, expected[:, 1], atol=4 * np.sqrt(0.25 / 20_000))
    np.testing.assert_array_equal(pex.choose(q, 10.0, None), [1, 0])  # without a key: the argmax


def test_evaluation_is_the_greedy_choice_between_the_two_means():
    online = pex.switch_to_online(_pretrained(), ONLINE, "reset")
    obs = tiny_batch(3)["observations"]
    frozen = online.actor.apply_fn(online.frozen_actor_params, obs)[0]
    new = online.actor.apply_fn(online.actor.params, obs)[0]
    q = [np.asarray(online.critic.apply_fn(online.critic.params, obs, a)).min(0) for a in (frozen, new)]
    expected = np.where((q[1] > q[0])[:, None], np.asarray(new), np.asarray(frozen))
    np.testing.assert_allclose(pex.eval_action(online, obs), expected, rtol=1e-6)
    before = _pretrained()  # before the switch: IQL's policy mean
    np.testing.assert_allclose(pex.eval_action(before, obs), before.actor.apply_fn(before.actor.params, obs)[0])


def test_exploring_actions_come_from_one_of_the_two_policies_unclipped():
    online = pex.switch_to_online(_pretrained(), ONLINE, "reset")
    obs = jnp.ones(5)
    frozen = np.asarray(online.actor.apply_fn(online.frozen_actor_params, obs)[0])
    for clip in (False, True):
        config = dataclasses.replace(ONLINE, clip_sample=clip)
        explore = jax.jit(pex.explore, static_argnames="config")
        picks = [np.asarray(explore(online, obs, jax.random.PRNGKey(i), jnp.asarray(0), config)) for i in range(40)]
        from_frozen = [np.allclose(p, frozen) for p in picks]
        assert 0 < sum(from_frozen) < len(picks)  # both policies are drawn (the Q values are close at init)
        assert all(np.all(np.abs(p) <= 1.0) for p in picks) == clip  # π_θ's sample as drawn, unless asked


def test_the_update_fits_pi_theta_to_the_unclipped_composite_action():
    """π_θ's AWR loss on a_c drawn (with the update's key) from the critics and V just stepped,
    π_θ's sample left unclipped (pex/algorithms/pex.py: policy_update)."""
    online = pex.switch_to_online(_pretrained(), ONLINE, "reset")
    batch, key = tiny_batch(7, 64), jax.random.PRNGKey(5)
    new, info = pex.update(online, batch, key, ONLINE)
    moved = new.replace(actor=online.actor)  # the critics, targets and V the policy step reads
    obs = batch["observations"]
    chosen, _ = pex.composite_action(moved, obs, key, ONLINE.inv_temperature)
    assert np.abs(np.asarray(chosen)).max() > 1.0  # the case under test: samples beyond the bounds
    adv = pex.min_q(new.critic, new.target_critic_params, obs, chosen) - new.value.apply_fn(new.value.params, obs)
    w = np.minimum(np.exp(ONLINE.advantage_temperature * np.asarray(adv)), ONLINE.max_weight)
    mean, log_std = online.actor.apply_fn(online.actor.params, obs)
    logp = np.asarray(gaussian_log_prob(chosen, mean, log_std))
    assert float(info["actor_loss"]) == pytest.approx(-np.mean(w * logp), rel=1e-4)


def test_the_online_loop_steps_and_stores_pi_thetas_unclipped_sample(monkeypatch):
    """training.py sends the exploring action to the environment and stores that same action;
    the environment (MuJoCo's ctrlrange) clamps the controls itself."""
    import enoto.replay.buffer as replay
    from enoto.envs import make_env
    from enoto.run.training import PhaseContext, finetune

    run = build_run_config(
        "pex", "Hopper-v5", "d.hdf5", preset="smoke", overrides={"online_steps": 30, "learning_starts": 100}
    )
    buffers, sent = [], []
    real_buffer = replay.new_buffer
    monkeypatch.setattr(replay, "new_buffer", lambda *a, **k: buffers.append(real_buffer(*a, **k)) or buffers[-1])
    env = make_env("Hopper-v5", seed=0)
    real_step = env.step
    monkeypatch.setattr(env, "step", lambda action: sent.append(np.asarray(action)) or real_step(action))
    pretrained = pex.create_agent(jax.random.PRNGKey(0), 11, 3, run.offline)
    state = pex.switch_to_online(pretrained, run.online, "reset")
    finetune(state, run.online, env, PhaseContext(run, None, None, make_env("Hopper-v5"), None, progress=False))
    stored = buffers[0].arrays["actions"][:30]
    np.testing.assert_allclose(stored, np.stack(sent), rtol=1e-6)
    assert np.abs(stored).max() > 1.0


def test_checkpoint_round_trips_bit_exactly_after_the_switch(tmp_path):
    online = pex.switch_to_online(_pretrained(), ONLINE, "reset")
    path = checkpoints.save(tmp_path / "pex.ckpt", online, ONLINE, {"phase": "online", "step": 3})
    state, config, meta = checkpoints.load(path)
    assert meta["learner"] == "pex" and config == ONLINE and checkpoints.params_equal(state, online)
    assert checkpoints.params_equal(state.frozen_actor_params, online.frozen_actor_params) and bool(state.expanded)


def test_the_method_follows_the_official_locomotion_settings():
    run = build_run_config("pex", "Hopper-v5", "data.hdf5", preset="paper")
    assert (run.offline.expand, run.online.expand) == (False, True)
    assert (run.online.expectile, run.online.advantage_temperature, run.online.inv_temperature) == (0.9, 10.0, 10.0)
    assert run.online.reward_normalization == "none" and run.online.hidden_dims == (256, 256)
    assert run.offline_ratio == 0.5 and run.online_buffer == "empty" and run.switch_optimizers == "reset"
    assert run.offline.actor_lr_decay_steps == run.offline_steps and run.online.actor_lr_decay_steps == 0
    assert (
        run.learning_starts == 5000 and build_run_config("pex", "Hopper-v5", "d", preset="smoke").learning_starts == 100
    )
    assert (run.online.clip_sample, run.online.switch_target) == (False, "keep")
    assert (run.offline.advantage_value, run.offline.critic_target_value) == ("before_step", "before_step")
    with pytest.raises(ValueError, match="inv_temperature"):
        dataclasses.replace(ONLINE, inv_temperature=0.0).validate()
