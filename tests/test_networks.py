import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from enoto.networks import EnsembleCritic, tanh_gaussian_sample


@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_vectorized_critic_equals_loop_over_members(dtype):
    dt = jnp.bfloat16 if dtype == "bfloat16" else jnp.float32
    n, hidden = 5, (16, 8)
    ensemble = EnsembleCritic(n, hidden, dt)
    single = EnsembleCritic(1, hidden, dt)
    obs, act = jnp.asarray(np.random.default_rng(0).normal(size=(9, 4)), jnp.float32), jnp.ones((9, 2)) * 0.3
    params = ensemble.init(jax.random.PRNGKey(0), obs, act)
    q = ensemble.apply(params, obs, act)  # (N, B)
    assert q.shape == (n, 9)
    for i in range(n):
        member = jax.tree_util.tree_map(lambda x: x[i : i + 1], params)
        np.testing.assert_allclose(q[i], single.apply(member, obs, act)[0], rtol=1e-6 if dtype == "float32" else 1e-2)
    # members differ: independent initialisation
    assert not np.allclose(q[0], q[1])


def test_tanh_gaussian_log_prob_matches_change_of_variables():
    mean = jnp.asarray([[0.3, -1.2], [2.0, 0.1]])
    log_std = jnp.asarray([[-0.5, 0.2], [0.0, -1.0]])
    a, logp = tanh_gaussian_sample(jax.random.PRNGKey(0), mean, log_std)
    u = np.arctanh(np.clip(np.asarray(a, np.float64), -1 + 1e-7, 1 - 1e-7))
    std = np.exp(np.asarray(log_std, np.float64))
    normal = -0.5 * ((u - np.asarray(mean)) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)
    expected = (normal - np.log(1 - np.tanh(u) ** 2)).sum(-1)
    np.testing.assert_allclose(logp, expected, rtol=1e-3, atol=1e-3)
    assert np.all(np.abs(a) < 1)
