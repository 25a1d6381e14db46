import jax.numpy as jnp
import numpy as np

from enoto.ensemble import exploration


def test_sunrise_weights_bounded_and_decreasing_in_spread():
    spreads = np.array([0.0, 0.01, 0.1, 1.0, 10.0])
    base = np.random.default_rng(0).normal(size=(10, 1))
    q = jnp.asarray(base / base.std() * spreads[None, :], jnp.float32)  # member std = spread
    w = np.asarray(exploration.sunrise_weights(q, 10.0, "sample"))
    assert np.all(w >= 0.5) and np.all(w <= 1.0)
    assert np.isclose(w[0], 1.0)
    assert np.all(np.diff(w) < 0)


def test_sunrise_batch_mode_is_one_scalar_and_none_is_ones():
    q = jnp.asarray(np.random.default_rng(1).normal(size=(4, 6)), jnp.float32)
    w = np.asarray(exploration.sunrise_weights(q, 10.0, "batch"))
    expected = 1 / (1 + np.exp(np.std(np.asarray(q).mean(1)) * 10.0)) + 0.5
    np.testing.assert_allclose(w, np.full(6, expected), rtol=1e-5)
    assert np.all(np.asarray(exploration.sunrise_weights(q, 10.0, "none")) == 1.0)


def test_ucb_picks_the_candidate_with_the_highest_score():
    rng = np.random.default_rng(2)
    q = rng.normal(size=(5, 8)).astype(np.float32)
    candidates = rng.uniform(-1, 1, (8, 3)).astype(np.float32)
    for lam in (0.0, 1.0, 10.0):
        scores = [q[:, k].mean() + lam * q[:, k].std() for k in range(8)]
        chosen = exploration.ucb_select(jnp.asarray(candidates), jnp.asarray(q), lam, ddof=0)
        np.testing.assert_array_equal(chosen, candidates[int(np.argmax(scores))])


def test_bootstrap_masks_keep_one_member_on_and_are_about_half():
    masks = exploration.bootstrap_masks(np.random.default_rng(0), 4000, 3)
    assert masks.shape == (4000, 3) and set(np.unique(masks)) <= {0.0, 1.0}
    assert np.all(masks.sum(axis=1) >= 1)
    assert 0.45 < masks.mean() < 0.65  # Bernoulli(0.5), raised slightly by the at-least-one rule


def test_head_select_follows_the_chosen_member():
    q = jnp.asarray([[0.0, 5.0, 1.0], [9.0, 0.0, 1.0]])
    candidates = jnp.arange(6.0).reshape(3, 2)
    np.testing.assert_array_equal(exploration.head_select(candidates, q, jnp.asarray(0)), candidates[1])
    np.testing.assert_array_equal(exploration.head_select(candidates, q, jnp.asarray(1)), candidates[0])


def test_oac_shift_against_its_definition():
    rng = np.random.default_rng(3)
    mean, log_std, grad = rng.normal(size=4), rng.normal(size=4) * 0.3, rng.normal(size=4)
    delta = 23.53
    sigma = np.diag(np.exp(2 * log_std))
    expected = mean + np.sqrt(2 * delta) * sigma @ grad / np.sqrt(grad @ sigma @ grad)
    np.testing.assert_allclose(
        exploration.oac_shift(jnp.asarray(mean), jnp.asarray(log_std), jnp.asarray(grad), delta), expected, rtol=1e-5
    )
    # the shift has Mahalanobis length √(2δ): the KL constraint is active
    shift = expected - mean
    np.testing.assert_allclose(shift @ np.linalg.inv(sigma) @ shift, 2 * delta, rtol=1e-4)


def test_sunrise_batch_weight_is_the_reference_codes_mean_over_draws_of_the_member_std_of_batch_means():
    """E2O's ``update_critic``: for each of K draws a'_j, np.std over members of the member's batch
    mean (``compute_q_std``), averaged over the draws; one weight for the whole batch."""
    q_draws = np.random.default_rng(4).normal(size=(3, 5, 7)) * np.array([0.1, 1.0, 3.0])[:, None, None]
    stds = [np.std([q_draws[j, i].mean() for i in range(5)]) for j in range(3)]
    expected = 1 / (1 + np.exp(10.0 * np.mean(stds))) + 0.5
    w = exploration.sunrise_weights(jnp.zeros((5, 7)), 10.0, "batch", jnp.asarray(q_draws, jnp.float32))
    np.testing.assert_allclose(np.asarray(w), np.full(7, expected), rtol=1e-5)


def test_sacn_batch_weight_draws_n_fresh_policy_actions_and_the_legacy_setting_the_backups_one():
    import dataclasses

    import jax

    from enoto.agents import sacn
    from enoto.bench import synthetic_data
    from enoto.ensemble.networks import tanh_gaussian_sample

    cfg = sacn.SACNConfig(
        num_critics=4, hidden_dims=(16, 16), batch_size=8, sunrise_weighting="batch", sunrise_temperature=3.0
    )
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, cfg)
    batch = {k: jnp.asarray(v) for k, v in synthetic_data(8, 5, 2, 0).items()}
    k_next, k_rule = jax.random.PRNGKey(7), jax.random.PRNGKey(8)
    _, w = sacn.bellman_target(state, batch, (k_next, k_rule), jnp.asarray(1.0), cfg)
    mean, log_std = state.actor.apply_fn(state.actor.params, batch["next_observations"])
    draws = jax.random.fold_in(k_next, 1)  # one key for all N draws
    actions, _ = tanh_gaussian_sample(
        draws, jnp.broadcast_to(mean, (4, *mean.shape)), jnp.broadcast_to(log_std, (4, *mean.shape))
    )
    stds = [
        np.std(
            np.asarray(state.critic.apply_fn(state.target_critic_params, batch["next_observations"], a)).mean(axis=1)
        )
        for a in actions
    ]  # one draw per member, as the reference code's loop
    assert 0.55 < float(w[0]) < 0.95  # a weight the draws move (not saturated at 0.5 or 1)
    np.testing.assert_allclose(np.asarray(w), np.full(8, 1 / (1 + np.exp(3.0 * np.mean(stds))) + 0.5), rtol=1e-5)

    legacy = dataclasses.replace(cfg, sunrise_batch_samples=0)
    _, w_old = sacn.bellman_target(state, batch, (k_next, k_rule), jnp.asarray(1.0), legacy)
    a_next, _ = tanh_gaussian_sample(k_next, mean, log_std)  # the backup's own a'
    q = np.asarray(state.critic.apply_fn(state.target_critic_params, batch["next_observations"], a_next))
    np.testing.assert_allclose(
        np.asarray(w_old), np.full(8, 1 / (1 + np.exp(3.0 * np.std(q.mean(axis=1)))) + 0.5), rtol=1e-5
    )
    assert abs(float(w_old[0]) - float(w[0])) > 5e-5  # the draws differ from the backup's a'


def test_sacn_sample_weights_follow_each_transitions_member_disagreement():
    """Per transition (the ``sample`` weighting), w = sigmoid(−T std_i Q̄_i(s', a')) + 0.5 at the
    backup's a': rows where the target members disagree more get smaller weights, and the logged
    statistics are those of these weights."""
    import jax

    from enoto.agents import sacn
    from enoto.bench import synthetic_data
    from enoto.ensemble.networks import tanh_gaussian_sample

    cfg = sacn.SACNConfig(
        num_critics=5, hidden_dims=(16, 16), batch_size=32, sunrise_weighting="sample", sunrise_temperature=2.0
    )
    state = sacn.create_agent(jax.random.PRNGKey(3), 5, 2, cfg)
    batch = {k: jnp.asarray(v) for k, v in synthetic_data(32, 5, 2, 4).items()}
    batch["next_observations"] = batch["next_observations"] * jnp.linspace(0.1, 6.0, 32)[:, None]  # disagreement grows
    k_next, k_rule = jax.random.PRNGKey(7), jax.random.PRNGKey(8)
    _, w = sacn.bellman_target(state, batch, (k_next, k_rule), jnp.asarray(1.0), cfg)
    mean, log_std = state.actor.apply_fn(state.actor.params, batch["next_observations"])
    a_next, _ = tanh_gaussian_sample(k_next, mean, log_std)
    q = np.asarray(state.critic.apply_fn(state.target_critic_params, batch["next_observations"], a_next))  # (N, B)
    std = q.std(axis=0)
    np.testing.assert_allclose(np.asarray(w), 1 / (1 + np.exp(2.0 * std)) + 0.5, rtol=1e-5)
    order = np.argsort(std)
    assert np.all(np.diff(np.asarray(w)[order]) <= 1e-7) and np.ptp(np.asarray(w)) > 0.05  # varies, against the std
    stats = {k: float(v) for k, v in exploration.sunrise_weight_stats(w).items()}
    assert np.isclose(stats["sunrise_weight_std"], np.asarray(w).std(), rtol=1e-5)
    assert stats["sunrise_weight_low"] == np.mean(np.asarray(w) < exploration.SUNRISE_LOW_WEIGHT)


def test_sacn_ucb_acts_with_the_candidate_of_the_highest_mean_plus_lambda_std():
    """The learner's UCB call: over observations where λ changes the choice, its action is the
    candidate with the largest mean + λ std (the configured λ, not 0 or another)."""
    import dataclasses

    import jax

    from enoto.agents import sacn

    cfg = sacn.SACNConfig(num_critics=5, hidden_dims=(16, 16), exploration="ucb", ucb_lambda=10.0)
    state = sacn.create_agent(jax.random.PRNGKey(0), 5, 2, cfg)
    rng = np.random.default_rng(0)
    moved = 0
    for i in range(20):
        obs, key = jnp.asarray(rng.normal(size=5) * 3, jnp.float32), jax.random.PRNGKey(100 + i)
        candidates, q = exploration._candidates(state.actor, state.critic, obs, key, 5)
        chosen = np.asarray(sacn.explore_action(state, obs, key, cfg))
        by_lambda = {lam: np.asarray(exploration.ucb_select(candidates, q, lam, 1)) for lam in (0.0, 10.0)}
        np.testing.assert_allclose(chosen, by_lambda[10.0], rtol=1e-6)
        moved += not np.allclose(by_lambda[0.0], by_lambda[10.0])
    assert moved >= 3  # the test sees λ: at these observations the spread changes the choice
    greedy = dataclasses.replace(cfg, ucb_lambda=0.0)
    assert sacn.explore_action(state, obs, key, greedy).shape == (2,)
