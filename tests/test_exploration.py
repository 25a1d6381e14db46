import jax.numpy as jnp
import numpy as np

from enoto import exploration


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
    np.testing.assert_allclose(exploration.oac_shift(jnp.asarray(mean), jnp.asarray(log_std), jnp.asarray(grad), delta),
                               expected, rtol=1e-5)
    # the shift has Mahalanobis length √(2δ): the KL constraint is active
    shift = expected - mean
    np.testing.assert_allclose(shift @ np.linalg.inv(sigma) @ shift, 2 * delta, rtol=1e-4)
