import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from enoto.ensemble import targets


@pytest.fixture(params=[2, 3, 10])
def q(request):
    return jnp.asarray(np.random.default_rng(request.param).normal(size=(request.param, 7)), jnp.float32)


def test_min_and_mean_against_loops(q):
    n, b = q.shape
    qn = np.asarray(q)
    assert np.allclose(targets.min_q(q), [min(qn[i, j] for i in range(n)) for j in range(b)])
    assert np.allclose(targets.mean_q(q), [sum(qn[i, j] for i in range(n)) / n for j in range(b)], atol=1e-6)


def test_weighted_min_pair_is_mean_over_all_pairs(q):
    n = q.shape[0]
    qn = np.asarray(q, np.float64)
    pairs = list(itertools.combinations(range(n), 2))
    brute = np.mean([np.minimum(qn[i], qn[j]) for i, j in pairs], axis=0)
    assert len(pairs) == n * (n - 1) // 2
    np.testing.assert_allclose(targets.weighted_min_pair(q), brute, rtol=1e-5, atol=1e-6)


def test_random_min_pair_is_the_min_of_one_distinct_pair_per_update(q):
    n = q.shape[0]
    qn = np.asarray(q)
    seen = set()
    for seed in range(30):
        out = np.asarray(targets.random_min_pair(q, jax.random.PRNGKey(seed)))
        matches = [(i, j) for i, j in itertools.combinations(range(n), 2) if np.allclose(out, np.minimum(qn[i], qn[j]))]
        assert matches, "the output must be the elementwise min of one pair of distinct members, shared by the batch"
        seen.add(matches[0])
    assert len(seen) > 1 or n == 2


def test_random_min_pair_averages_to_weighted_min_pair():
    q = jnp.asarray(np.random.default_rng(0).normal(size=(5, 4)), jnp.float32)
    draws = jax.vmap(lambda k: targets.random_min_pair(q, k))(jax.random.split(jax.random.PRNGKey(0), 20000))
    np.testing.assert_allclose(draws.mean(0), targets.weighted_min_pair(q), atol=0.03)


def test_rem_is_a_convex_combination_drawn_once(q):
    key = jax.random.PRNGKey(3)
    kappa = np.asarray(jax.random.uniform(key, (q.shape[0],)))
    kappa = kappa / kappa.sum()
    np.testing.assert_allclose(targets.rem(q, key), (kappa[:, None] * np.asarray(q)).sum(0), rtol=1e-5, atol=1e-6)
    out = np.asarray(targets.rem(q, jax.random.PRNGKey(4)))
    assert np.all(out >= np.asarray(q).min(0) - 1e-6) and np.all(out <= np.asarray(q).max(0) + 1e-6)


@pytest.mark.parametrize("rule", ["weighted_min_pair", "random_min_pair"])
def test_pair_rules_need_two_critics(rule):
    with pytest.raises(ValueError, match="at least 2 critics"):
        targets.get_target_rule(rule)(jnp.ones((1, 3)), jax.random.PRNGKey(0))


def test_every_rule_maps_n_by_b_to_b(q):
    for name, rule in targets.TARGET_RULES.items():
        assert rule(q, jax.random.PRNGKey(0)).shape == (q.shape[1],), name
