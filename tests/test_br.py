"""Balanced Replay against its definition: the ensemble policy's moments, the density ratio's
minimiser, normalised priorities, the sum tree's draw frequencies and the replay's initial mass,
the offline agents as independent CQL updates, the switch, and checkpoints."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from enoto.agents import br, sacn
from enoto.agents import learner as learners
from enoto.bench import synthetic_data
from enoto.replay.balanced import BalancedReplay, SumTree
from enoto.replay.buffer import ReplayBuffer
from enoto.run import checkpoints
from enoto.run.methods import build_run_config

OFFLINE = br.BRConfig(num_agents=3, hidden_dims=(16, 16), batch_size=8, conservative_weight=5.0, cql_num_samples=3)
ONLINE = dataclasses.replace(OFFLINE, conservative_weight=0.0)


def _batch(seed=0, size=8, ratio=True):
    batch = {k: jnp.asarray(v) for k, v in synthetic_data(size, 5, 2, seed).items()}
    if ratio:
        other = synthetic_data(size, 5, 2, seed + 100)
        batch.update(
            ratio_offline_observations=batch["observations"],
            ratio_offline_actions=batch["actions"],
            ratio_online_observations=jnp.asarray(other["observations"]),
            ratio_online_actions=jnp.asarray(other["actions"]),
        )
    return batch


def _arrays(n=50):
    return synthetic_data(n, 11, 3, 0)


def test_the_ensemble_policy_matches_the_mixtures_first_two_moments():
    rng = np.random.default_rng(0)
    means, log_stds = rng.normal(size=(4, 6, 2)), rng.normal(size=(4, 6, 2)) * 0.3
    mean, log_std = br.ensemble_gaussian(jnp.asarray(means), jnp.asarray(log_stds))
    var = np.mean(np.exp(2 * log_stds) + means**2, axis=0) - means.mean(0) ** 2  # E[x²] − E[x]² of the mixture
    np.testing.assert_allclose(mean, means.mean(0), rtol=1e-5, atol=1e-7)  # float32
    np.testing.assert_allclose(np.exp(2 * np.asarray(log_std)), var, rtol=1e-5)
    one_mean, one_log_std = br.ensemble_gaussian(jnp.asarray(means[:1]), jnp.asarray(log_stds[:1]))
    np.testing.assert_allclose(one_log_std, log_stds[0], rtol=1e-5, atol=1e-6)  # one member is itself


def test_the_density_ratio_loss_is_minimised_by_the_ratio_of_two_known_distributions():
    p_off, p_on = np.asarray([0.5, 0.3, 0.2]), np.asarray([0.1, 0.3, 0.6])  # three states, known densities

    # The loss as expectations: sample weights instead of samples (the same objective, exactly).
    def loss(log_w):
        w = jnp.exp(log_w)
        return jnp.sum(p_off * -jnp.log(2 / (w + 1) + 1e-10)) - jnp.sum(p_on * jnp.log(2 * w / (w + 1) + 1e-10))

    opt = optax.adam(0.05)

    def step(carry, _):
        log_w, state = carry
        updates, state = opt.update(jax.grad(loss)(log_w), state)
        return (optax.apply_updates(log_w, updates), state), None

    (log_w, _), _ = jax.lax.scan(step, (jnp.zeros(3), opt.init(jnp.zeros(3))), None, length=2000)
    np.testing.assert_allclose(np.exp(log_w), p_on / p_off, rtol=1e-3)
    # and br.ratio_loss is that objective on samples: equal to the weighted form on an exact sample
    off, on = np.repeat(np.arange(3), (p_off * 10).astype(int)), np.repeat(np.arange(3), (p_on * 10).astype(int))
    w = np.exp(np.asarray(log_w))
    assert float(br.ratio_loss(jnp.asarray(w[off]), jnp.asarray(w[on]))) == pytest.approx(float(loss(log_w)), rel=1e-5)


def test_priorities_are_normalised_by_the_offline_mean_and_clipped():
    w_off = jnp.asarray([0.5, 1.0, 2.0, 4.0])
    p = br.priorities(w_off, w_off, 5.0)
    assert float(jnp.mean(p)) == pytest.approx(1.0, rel=1e-6)
    np.testing.assert_allclose(p, w_off**0.2 / jnp.mean(w_off**0.2), rtol=1e-6)
    extreme = br.priorities(jnp.asarray([0.0, 1e30]), jnp.asarray([1.0]), 1.0)
    np.testing.assert_allclose(extreme, [1e-3, 1e3])


def test_the_sum_tree_draws_in_proportion_to_the_priorities():
    tree = SumTree(5)
    tree.set(np.arange(5), np.asarray([1.0, 0.0, 3.0, 4.0, 2.0]))
    tree.set(np.asarray([4]), np.asarray([0.0]))  # a change reaches the sums
    assert tree.total == pytest.approx(8.0)
    rng = np.random.default_rng(0)
    leaves = tree.find(rng.random(40_000) * tree.total)
    freq = np.bincount(leaves, minlength=5) / len(leaves)
    np.testing.assert_allclose(freq, [1 / 8, 0, 3 / 8, 4 / 8, 0], atol=0.01)


def test_new_online_transitions_start_with_the_configured_share_of_the_mass():
    rng = np.random.default_rng(0)
    offline = synthetic_data(5000, 5, 2, 0)
    online = ReplayBuffer(2000, 5, 2)
    replay = BalancedReplay(offline, online, online_fraction=0.25)
    for _ in range(1000):
        slot = online.cursor
        online.add(rng.normal(size=5), rng.uniform(-1, 1, 2), 0.0, rng.normal(size=5), False)
        replay.added(slot)
    online_mass = replay.tree.leaves(5000 + 2000)[5000:].sum()
    assert online_mass / replay.tree.total == pytest.approx(0.25)
    batch, leaves = replay.sample(rng, 64)
    on = leaves >= 5000
    np.testing.assert_array_equal(batch["observations"][on], online.arrays["observations"][leaves[on] - 5000])
    np.testing.assert_array_equal(batch["observations"][~on], offline["observations"][leaves[~on]])
    replay.update(leaves, np.full(64, 7.0))
    assert replay.max_priority == max(7.0, 5000 * 0.25 / (0.75 * 1000))


def test_offline_agents_are_independent_cql_updates():
    state = br.create_agent(jax.random.PRNGKey(0), 5, 2, OFFLINE)
    new, info = jax.jit(br.update, static_argnames="config")(state, _batch(ratio=False), jax.random.PRNGKey(1), OFFLINE)
    keys = jax.random.split(jax.random.PRNGKey(1), OFFLINE.num_agents)
    for a in range(OFFLINE.num_agents):  # the vmapped ensemble equals a loop over its agents
        alone, _ = sacn.update_jit(
            learners.unstack(state.agents, a), _batch(ratio=False), keys[a], br.agent_config(OFFLINE)
        )
        for x, y in zip(
            jax.tree_util.tree_leaves(learners.unstack(new.agents, a).critic.params),
            jax.tree_util.tree_leaves(alone.critic.params),
        ):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    assert bool(info["finite"]) and float(info["conservative_penalty"]) != 0.0


@pytest.mark.parametrize("switch_target", ["critic", "keep"])
def test_the_switch_keeps_the_agents_and_starts_alpha_and_the_ratio_afresh(switch_target):
    """The official code loads each agent's critics into its targets as well (``critic``, the
    default); ``keep`` keeps the offline targets."""
    state = br.create_agent(jax.random.PRNGKey(0), 5, 2, OFFLINE)
    state, _ = jax.jit(br.update, static_argnames="config")(state, _batch(ratio=False), jax.random.PRNGKey(1), OFFLINE)
    assert not checkpoints.params_equal(state.agents.target_critic_params, state.agents.critic.params)
    online = br.switch_to_online(state, dataclasses.replace(ONLINE, switch_target=switch_target), "reset")
    assert checkpoints.params_equal(online.agents.actor.params, state.agents.actor.params)
    assert checkpoints.params_equal(online.agents.critic.params, state.agents.critic.params)
    targets = state.agents.critic.params if switch_target == "critic" else state.agents.target_critic_params
    assert checkpoints.params_equal(online.agents.target_critic_params, targets)
    assert float(online.temperature.apply_fn(online.temperature.params)) == pytest.approx(ONLINE.initial_temperature)
    w = online.ratio.apply_fn(online.ratio.params, _batch()["observations"], _batch()["actions"])
    assert w.shape == (8,) and bool(jnp.all(w >= 0))


def test_online_updates_change_every_network_and_return_a_priority_per_transition(tmp_path):
    state = br.switch_to_online(br.create_agent(jax.random.PRNGKey(0), 5, 2, OFFLINE), ONLINE, "reset")
    new, info = jax.jit(br.update, static_argnames="config")(state, _batch(), jax.random.PRNGKey(2), ONLINE)
    assert info["priorities"].shape == (8,) and bool(jnp.all(info["priorities"] >= 1e-3)) and bool(info["finite"])
    for get in (
        lambda s: s.agents.actor.params,
        lambda s: s.agents.critic.params,
        lambda s: s.ratio.params,
        lambda s: s.temperature.params,
    ):
        assert not checkpoints.params_equal(get(new), get(state))
    path = checkpoints.save(tmp_path / "br.ckpt", new, ONLINE, {"phase": "online", "step": 1})
    loaded, config, meta = checkpoints.load(path)
    assert meta["learner"] == "br" and config == ONLINE and checkpoints.params_equal(loaded, new)


def test_the_method_is_five_cql_agents_then_sac_with_balanced_replay():
    run = build_run_config("br", "Hopper-v5", "data.hdf5", preset="paper")
    assert run.offline.num_agents == run.online.num_agents == 5 and run.online.hidden_dims == (256, 256)
    assert run.offline.conservative_weight == 5.0 and run.online.conservative_weight == 0.0
    agent = br.agent_config(run.offline)  # each offline agent is enoto's CQL: α first, at CQL's rates
    assert (agent.temperature_order, agent.temperature_lr, agent.actor_lr, agent.backup) == (
        "first",
        1e-4,
        1e-4,
        "deterministic",
    )
    replays = [
        learners.get("br").make_replay(c, run, 11, 3, _arrays(), np.random.default_rng(0))
        for c in (run.online, run.offline)
    ]
    assert [type(r).__name__ for r in replays] == ["BalancedOnlineReplay", "Replay"]
    assert (run.online.priority_temperature, run.online.init_online_fraction, run.online.batch_size) == (5.0, 0.5, 256)
    assert run.switch_optimizers == "reset" and run.offline_ratio == 0.0 and run.online_buffer == "empty"


@pytest.mark.parametrize("form", ["log_alpha", "alpha"])
def test_the_online_temperature_step_is_the_official_log_alpha_loss_by_default(form):
    """d(loss)/d(log α) = −mean(log π + H̄) for the official −log α · mean(log π + H̄); α times
    that for the α form. One online update's α then moves by Adam's first step, −lr · sign."""
    config = dataclasses.replace(ONLINE, temperature_loss_form=form, initial_temperature=0.5)
    state = br.switch_to_online(br.create_agent(jax.random.PRNGKey(0), 5, 2, OFFLINE), config, "reset")
    logp = jnp.asarray([-1.5, 0.3, 2.0])
    grad = jax.grad(lambda p: sacn.temperature_objective(state.temperature.apply_fn, p, logp, -2.0, form))(
        state.temperature.params
    )
    gap = -(float(jnp.mean(logp)) - 2.0)  # −mean(log π + H̄), H̄ = −2
    (g,) = jax.tree_util.tree_leaves(grad)
    assert float(g) == pytest.approx(gap * (1.0 if form == "log_alpha" else 0.5), rel=1e-5)
    assert br.BRConfig().temperature_loss_form == "log_alpha" and br.BRConfig().switch_target == "critic"
