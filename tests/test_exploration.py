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
        chosen = exploration.ucb_select(jnp.asarray(candidates), jnp.asarray(q), lam)
        np.testing.assert_array_equal(chosen, candidates[int(np.argmax(scores))])
