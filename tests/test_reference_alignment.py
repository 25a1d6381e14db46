"""The learner as the reference code computes it (docs/algorithms.md): the online warm-up, CQL's
penalty reduction and backup, the switch's optimiser states, UCB's std and evaluation seeds."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from enoto.agents import learner as learners
from enoto.agents import sacn
from enoto.bench import synthetic_data
from enoto.ensemble import exploration
from enoto.envs import make_env
from enoto.run import checkpoints, methods, migration
from enoto.run.experiment import switch_to_online
from enoto.run.methods import RunConfig, build_run_config
from enoto.run.training import PhaseContext, finetune

SMALL = sacn.SACNConfig(num_critics=4, hidden_dims=(32, 32), batch_size=64, cql_num_samples=4)


def _agent(config=SMALL, seed=0):
    return sacn.create_agent(jax.random.PRNGKey(seed), 5, 2, config)


def _batch(seed=0, n=64):
    return {k: jnp.asarray(v) for k, v in synthetic_data(n, 5, 2, seed).items()}


# --- the online warm-up ---------------------------------------------------------------------


@pytest.mark.parametrize("method", list(methods.METHODS))
def test_only_methods_without_pretraining_get_a_random_warm_up(method):
    run = build_run_config(method, "Hopper-v5", "data.hdf5", preset="cpu")
    assert run.random_steps == (0 if run.pretrained else run.learning_starts)


@pytest.mark.parametrize("method,random_steps", [("cql-sac", 0), ("sac", 100)])
def test_first_online_transitions_are_the_policys_actions(monkeypatch, method, random_steps):
    """A pre-trained run's first stored actions are what the policy chose; only a run from
    scratch starts with uniform actions (the bug: every run began with 1,000 uniform steps)."""
    import enoto.replay.buffer as replay

    run = build_run_config(
        method,
        "Hopper-v5",
        "data.hdf5" if method != "sac" else None,
        preset="smoke",
        overrides={"online_steps": 110, "learning_starts": 100},
    )
    assert run.random_steps == random_steps
    chosen, buffers = [], []
    real_explore, real_buffer, real_fused = (
        learners.explore_actions,
        replay.new_buffer,
        learners.update_and_explore_seeds,
    )

    def fused(*a):  # the update call that also computes the next step's actions
        out = real_fused(*a)
        if out[2] is not None:
            chosen.append(np.asarray(out[2]))
        return out

    monkeypatch.setattr(
        learners, "explore_actions", lambda *a: chosen.append(np.asarray(real_explore(*a))) or chosen[-1]
    )
    monkeypatch.setattr(learners, "update_and_explore_seeds", fused)
    monkeypatch.setattr(replay, "new_buffer", lambda *a, **k: buffers.append(real_buffer(*a, **k)) or buffers[-1])
    state = sacn.create_agent(jax.random.PRNGKey(0), 11, 3, run.online)
    finetune(
        state,
        run.online,
        make_env("Hopper-v5", seed=0),
        PhaseContext(run, None, None, make_env("Hopper-v5"), None, progress=False),
    )
    # one set per step, plus the last step's update call's actions for a step that never comes
    assert len(chosen) == 110 - random_steps + 1
    stored = buffers[0].arrays["actions"][:110]
    np.testing.assert_array_equal(stored[random_steps:], np.concatenate(chosen)[: 110 - random_steps])


# --- CQL's penalty and backup ---------------------------------------------------------------


def test_reduce_penalty_mean_and_sum():
    p = jnp.asarray([1.0, 2.0, 6.0])
    assert float(sacn.reduce_penalty(p, "mean")) == pytest.approx(3.0)
    assert float(sacn.reduce_penalty(p, "sum")) == pytest.approx(9.0)


def test_penalty_averaged_over_members_weighs_each_member_beta_over_n():
    """The mean reduction with β is the sum reduction with β/N: the same critic gradient."""
    n = SMALL.num_critics
    mean_cfg = dataclasses.replace(SMALL, conservative_weight=5.0, conservative_reduction="mean")
    sum_cfg = dataclasses.replace(SMALL, conservative_weight=5.0 / n, conservative_reduction="sum")
    summed_full = dataclasses.replace(SMALL, conservative_weight=5.0, conservative_reduction="sum")
    state, batch, key = _agent(mean_cfg), _batch(), jax.random.PRNGKey(3)
    a, _ = sacn.update_jit(state, batch, key, mean_cfg)
    b, _ = sacn.update_jit(state, batch, key, sum_cfg)
    c, _ = sacn.update_jit(state, batch, key, summed_full)
    for x, y in zip(jax.tree_util.tree_leaves(a.critic.params), jax.tree_util.tree_leaves(b.critic.params)):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    assert not checkpoints.params_equal(a.critic.params, c.critic.params)


def _target_by_hand(state, batch, config, next_actions, entropy):
    q_next = np.asarray(state.critic.apply_fn(state.target_critic_params, batch["next_observations"], next_actions))
    t = q_next.min(axis=0) - entropy
    return np.asarray(batch["rewards"]) + config.discount * (1 - np.asarray(batch["terminals"])) * t


def test_deterministic_backup_is_min_of_target_critics_at_the_mean_action_without_entropy():
    cfg = dataclasses.replace(SMALL, conservative_weight=5.0, backup="deterministic")
    state, batch = _agent(cfg), _batch()
    mean, _ = state.actor.apply_fn(state.actor.params, batch["next_observations"])
    expected = _target_by_hand(state, batch, cfg, jnp.tanh(mean), 0.0)
    for key in (0, 1):
        _, info = sacn.update_jit(state, batch, jax.random.PRNGKey(key), cfg)
        np.testing.assert_allclose(float(info["target_q"]), expected.mean(), rtol=1e-5)


def test_soft_backup_samples_the_next_action_and_subtracts_the_entropy_term():
    from enoto.ensemble.networks import tanh_gaussian_sample

    cfg = dataclasses.replace(SMALL, backup="soft", temperature_order="last")  # α before the update
    state, batch, key = _agent(cfg), _batch(), jax.random.PRNGKey(5)
    k_next = jax.random.split(key, 4)[0]  # the update's first key draws a'
    mean, log_std = state.actor.apply_fn(state.actor.params, batch["next_observations"])
    actions, log_prob = tanh_gaussian_sample(k_next, mean, log_std)
    alpha = float(state.temperature.apply_fn(state.temperature.params))
    expected = _target_by_hand(state, batch, cfg, actions, alpha * np.asarray(log_prob))
    _, info = sacn.update_jit(state, batch, key, cfg)
    np.testing.assert_allclose(float(info["target_q"]), expected.mean(), rtol=1e-5)


def test_cql_methods_use_the_reference_definitions():
    for method in ("enoto-cql", "cqln-sacn", "cql-sac", "cql-cql"):
        run = build_run_config(method, "Hopper-v5", "data.hdf5", preset="cpu")
        assert (run.offline.backup, run.offline.conservative_reduction, run.offline.conservative_weight) == (
            "deterministic",
            "mean",
            5.0,
        )
        # CQL kept online (cql-cql) keeps its backup; SAC-N online is soft
        assert run.online.backup == ("deterministic" if method == "cql-cql" else "soft")
    assert build_run_config("sac", "Hopper-v5", None).online.backup == "soft"


def test_enoto_collects_online_with_the_policys_sample_as_the_reference_script():
    """E2O-online.py calls fit_online without an explorer: d3rlpy samples π (no UCB, no warm-up)."""
    for preset in ("paper", "cpu", "smoke"):
        run = build_run_config("enoto-cql", "Hopper-v5", "data.hdf5", preset=preset)
        assert (run.online.exploration, run.random_steps) == ("none", 0)
        assert (run.online.target_rule, run.online.sunrise_weighting) == ("weighted_min_pair", "sample")


def test_defaults_are_the_reference_codes():
    cfg, run = sacn.SACNConfig(), RunConfig("m", "cpu", "Hopper-v5", None, 0, None, sacn.SACNConfig(), 0, 0)
    assert (cfg.conservative_reduction, cfg.backup, cfg.ucb_std_ddof, cfg.temperature_order) == (
        "mean",
        "soft",
        1,
        "first",
    )
    assert (run.switch_optimizers, run.eval_seed_stride, run.random_steps) == ("restore", 1000, 0)


# --- the temperature's place in the update -------------------------------------------------


def _temperature_by_hand(state, obs, key, cfg):
    """log α after one Adam step on α · mean[−log π(a|s) + |A|], a ~ π(·|s) drawn with ``key``."""
    from enoto.ensemble.networks import tanh_gaussian_sample

    _, log_prob = tanh_gaussian_sample(key, *state.actor.apply_fn(state.actor.params, obs))
    step, _ = sacn._temperature_step(state.temperature, log_prob, -float(state.action_dim))
    return step


def test_temperature_steps_first_and_the_critics_and_actor_use_the_new_alpha():
    """The reference order (d3rlpy 1.x ``_update``): α steps on a fresh sample of π(·|s) before the
    critics; the target's entropy term and the reported α are the new α."""
    from enoto.ensemble.networks import tanh_gaussian_sample

    cfg = dataclasses.replace(SMALL, backup="soft", temperature_lr=0.1)
    assert cfg.temperature_order == "first"
    state, batch, key = _agent(cfg), _batch(), jax.random.PRNGKey(5)
    stepped = _temperature_by_hand(state, batch["observations"], jax.random.fold_in(key, 4), cfg)
    new_alpha = float(stepped.apply_fn(stepped.params))
    old_alpha = float(state.temperature.apply_fn(state.temperature.params))
    assert abs(new_alpha - old_alpha) > 1e-3  # the step is large enough to tell the orders apart
    mean, log_std = state.actor.apply_fn(state.actor.params, batch["next_observations"])
    actions, log_prob = tanh_gaussian_sample(jax.random.split(key, 4)[0], mean, log_std)
    new_state, info = sacn.update_jit(state, batch, key, cfg)
    np.testing.assert_allclose(float(info["temperature"]), new_alpha, rtol=1e-6)
    np.testing.assert_allclose(
        float(new_state.temperature.apply_fn(new_state.temperature.params)), new_alpha, rtol=1e-6
    )
    expected = _target_by_hand(state, batch, cfg, actions, new_alpha * np.asarray(log_prob))
    np.testing.assert_allclose(float(info["target_q"]), expected.mean(), rtol=1e-5)


def test_temperature_last_uses_the_old_alpha_and_the_actor_steps_log_prob():
    cfg = dataclasses.replace(SMALL, backup="soft", temperature_lr=0.1, temperature_order="last")
    state, batch, key = _agent(cfg), _batch(), jax.random.PRNGKey(5)
    old_alpha = float(state.temperature.apply_fn(state.temperature.params))
    new_state, info = sacn.update_jit(state, batch, key, cfg)
    assert float(info["temperature"]) == pytest.approx(old_alpha)
    # the actor step's sample: its entropy is what the temperature loss saw
    stepped, _ = sacn._temperature_step(state.temperature, -info["entropy"] * jnp.ones(cfg.batch_size), -2.0)
    np.testing.assert_allclose(
        float(new_state.temperature.apply_fn(new_state.temperature.params)),
        float(stepped.apply_fn(stepped.params)),
        rtol=1e-5,
    )
    first, _ = sacn.update_jit(state, batch, key, dataclasses.replace(cfg, temperature_order="first"))
    assert not checkpoints.params_equal(first.critic.params, new_state.critic.params)


def test_non_d3rlpy_sources_keep_their_temperature_order():
    """Cal-QL (CORL) and the dataset generator's behaviour SAC keep α from before its step; BR's
    offline agents are CQL as d3rlpy and the reference code step it (α first), a BR config of
    format 1 keeps "last"."""
    import inspect

    from enoto.agents import br
    from enoto.generation import locomotion as generation

    assert build_run_config("calql", "Hopper-v5", "data.hdf5").offline.temperature_order == "last"
    assert br.agent_config(br.BRConfig()).temperature_order == "first"
    assert br.agent_config(br.BRConfig(**migration.FORMAT1_LEARNERS["br"])).temperature_order == "last"
    assert 'temperature_order="last"' in inspect.getsource(generation)
    for method in ("enoto-cql", "cqln-sacn", "cql-sac", "cql-cql", "sac", "scratch"):
        run = build_run_config(method, "Hopper-v5", None if method in ("sac", "scratch") else "data.hdf5")
        assert run.online.temperature_order == "first"
        assert run.offline is None or run.offline.temperature_order == "first"


# --- the switch ---------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["restore", "reset"])
def test_switch_restores_or_resets_the_optimiser_states(mode):
    offline = dataclasses.replace(SMALL, conservative_weight=5.0, backup="deterministic")
    online = dataclasses.replace(SMALL, target_rule="weighted_min_pair", exploration="ucb")
    state, _ = learners.update_many(sacn.LEARNER, _agent(offline), _batch(0, 256), jax.random.PRNGKey(0), offline, 3)
    switched = switch_to_online(state, online, mode)
    fresh = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, online)
    for name in ("actor", "critic", "temperature"):
        assert checkpoints.params_equal(getattr(state, name).params, getattr(switched, name).params)
        expected = getattr(state if mode == "restore" else fresh, name).opt_state
        assert checkpoints.params_equal(expected, getattr(switched, name).opt_state)
    assert not checkpoints.params_equal(state.critic.opt_state, fresh.critic.opt_state)


# --- UCB's std and evaluation seeds ---------------------------------------------------------


@pytest.mark.parametrize("ddof", [0, 1])
def test_ucb_std_uses_its_ddof(ddof):
    q = np.random.default_rng(1).normal(size=(5, 7)).astype(np.float32)
    expected = q.mean(0) + 10.0 * q.std(0, ddof=ddof)
    np.testing.assert_allclose(exploration.ucb_scores(jnp.asarray(q), 10.0, ddof), expected, rtol=1e-5)


@pytest.mark.parametrize("ddof", [0, 1])
def test_ucb_exploration_scores_with_the_configs_ddof(monkeypatch, ddof):
    seen = []
    real = exploration.ucb_select
    monkeypatch.setattr(exploration, "ucb_select", lambda c, q, lam, d: seen.append(d) or real(c, q, lam, d))
    cfg = dataclasses.replace(SMALL, exploration="ucb", ucb_std_ddof=ddof)
    with jax.disable_jit():  # trace afresh, so the patched selection is the one called
        sacn._explore(_agent(cfg), jnp.ones(5), jax.random.PRNGKey(0), jnp.asarray(0), cfg)
    assert seen == [ddof]


def test_evaluation_episodes_of_different_seeds_do_not_overlap(monkeypatch):
    import enoto.run.training as training

    first = {}

    def recording(state, env, episodes, seed, **kwargs):
        first[len(first)] = set(range(seed, seed + episodes))
        return {"normalized_score": None}

    monkeypatch.setattr(training, "evaluate", recording)
    for seed in (0, 1, 2):
        run = build_run_config("sac", "Hopper-v5", None, seed=seed, preset="paper")
        PhaseContext(run, None, None, None, None, progress=False).evaluate(None, "online", 0, 0)
    assert all(len(first[i]) == 10 for i in range(3))
    assert not (first[0] & first[1]) and not (first[1] & first[2]) and not (first[0] & first[2])
    with pytest.raises(Exception, match="eval_seed_stride"):
        build_run_config("sac", "Hopper-v5", None, overrides={"eval_episodes": 20, "eval_seed_stride": 10})


@pytest.mark.parametrize("field", ["online_buffer", "switch_optimizers"])
def test_a_run_setting_outside_its_choices_is_refused(field):
    from enoto.errors import EnotoError

    run = build_run_config("cql-sac", "Hopper-v5", "data.hdf5", preset="smoke")
    with pytest.raises(EnotoError, match=f"{field} 'neither': expected one of"):
        dataclasses.replace(run, **{field: "neither"}).validate()


@pytest.mark.parametrize(
    "preset,method,dtype",
    [
        ("cpu", "enoto-cql", "bfloat16"),
        ("paper", "enoto-cql", "bfloat16"),
        ("cpu", "scratch", "bfloat16"),
        ("smoke", "enoto-cql", "float32"),
        ("cpu", "iql", "float32"),
        ("cpu", "lapo", "float32"),
    ],
)
def test_presets_compute_dtype(preset, method, dtype):
    """bfloat16 is the cpu and paper presets' dtype for the SAC-N / CQL-N learner only (its
    returns were checked against float32); the smoke preset and the other learners stay float32."""
    run = build_run_config(method, "Hopper-v5", None if method == "scratch" else "data.hdf5", preset=preset)
    assert run.online.compute_dtype == dtype
    assert run.offline is None or run.offline.compute_dtype == dtype


@pytest.mark.parametrize("preset,rate", [("paper", 3e-5), ("cpu", 1e-4), ("smoke", 3e-5)])
def test_presets_actor_rate(preset, rate):
    """The SAC-N / CQL-N actor's rate is the paper's 3e-5 except in the ``cpu`` preset, whose 1e-4
    is a declared departure (docs/algorithms.md, "Hyperparameters and presets"), in both phases."""
    for method in ("enoto-cql", "cqln-sacn", "cql-sac"):
        run = build_run_config(method, "Hopper-v5", "data.hdf5", preset=preset)
        assert (run.offline.actor_lr, run.online.actor_lr) == (rate, rate)
