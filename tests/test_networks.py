import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from enoto.ensemble.networks import EnsembleCritic, tanh_gaussian_log_prob, tanh_gaussian_sample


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


def test_tanh_gaussian_samples_log_prob_matches_change_of_variables():
    mean = jnp.asarray([[0.3, -1.2], [2.0, 0.1]])
    log_std = jnp.asarray([[-0.5, 0.2], [0.0, -1.0]])
    a, logp = tanh_gaussian_sample(jax.random.PRNGKey(0), mean, log_std)
    u = np.arctanh(np.clip(np.asarray(a, np.float64), -1 + 1e-7, 1 - 1e-7))
    std = np.exp(np.asarray(log_std, np.float64))
    normal = -0.5 * ((u - np.asarray(mean)) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)
    expected = (normal - np.log(1 - np.tanh(u) ** 2)).sum(-1)
    np.testing.assert_allclose(logp, expected, rtol=1e-3, atol=1e-3)
    assert np.all(np.abs(a) < 1)


def test_the_log_prob_of_given_actions_clips_at_the_bound_as_d3rlpy_1x():
    """At u = atanh(clip(a, ±(1 − 10⁻⁶))) in float32, as the fork's AWAC, actions at ±1 included."""
    actions = jnp.asarray([[1.0, -1.0], [0.3, -0.999]])
    mean = jnp.asarray([[0.5, -2.0], [0.1, 0.0]])
    log_std = jnp.asarray([[-3.0, -1.0], [0.0, -2.0]])
    bound = float(np.float32(1 - 1e-6))
    u = np.arctanh(np.clip(np.asarray(actions, np.float64), -bound, bound))
    std = np.exp(np.asarray(log_std, np.float64))
    normal = -0.5 * ((u - np.asarray(mean, np.float64)) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)
    expected = (normal - np.log(1 - np.tanh(u) ** 2)).sum(-1)
    np.testing.assert_allclose(tanh_gaussian_log_prob(actions, mean, log_std), expected, rtol=1e-4)
    assert np.all(np.isfinite(expected)) and expected[0] < -1000  # a = ±1 far from a σ = e⁻³ mean


def test_bf16_feature_major_matmul_backward_matches_float32_autodiff():
    from enoto.ensemble.networks import _bf16_feature_major_matmul, _materialised_transpose

    rng = np.random.default_rng(1)
    w = jnp.asarray(rng.normal(size=(3, 8, 5)), jnp.bfloat16)  # (N, in, out)
    x = jnp.asarray(rng.normal(size=(3, 8, 40)), jnp.bfloat16)  # (N, in, B)
    g = jnp.asarray(rng.normal(size=(3, 5, 40)), jnp.float32)  # (N, out, B)
    ref = jax.vjp(lambda w, x: jnp.einsum("nio,nib->nob", w.astype(jnp.float32), x.astype(jnp.float32)), w, x)[1](g)
    out = jax.vjp(lambda w, x: _bf16_feature_major_matmul(w, _materialised_transpose(w), x), w, x)[1](g)
    for a, b in zip(ref, out):
        a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
        assert np.max(np.abs(a - b)) <= 0.02 * np.max(np.abs(a))


@pytest.mark.parametrize("per_member", [False, True])
def test_bf16_critic_values_are_close_to_float32(per_member):
    rng = np.random.default_rng(3)
    obs = jnp.asarray(rng.normal(size=(3, 32, 4) if per_member else (32, 4)), jnp.float32)
    act = jnp.asarray(rng.uniform(-1, 1, (3, 32, 2) if per_member else (32, 2)), jnp.float32)
    params = EnsembleCritic(3, (16, 16)).init(jax.random.PRNGKey(0), obs, act)
    q32 = EnsembleCritic(3, (16, 16)).apply(params, obs, act)
    q16 = EnsembleCritic(3, (16, 16), jnp.bfloat16).apply(params, obs, act)
    assert q32.shape == q16.shape == (3, 32)
    assert float(jnp.max(jnp.abs(q32 - q16))) <= 0.03 * float(jnp.max(jnp.abs(q32)))


def test_bf16_critic_parameter_gradients_are_close_to_float32():
    obs = jnp.asarray(np.random.default_rng(1).normal(size=(32, 4)), jnp.float32)
    act = jnp.asarray(np.random.default_rng(2).uniform(-1, 1, (32, 2)), jnp.float32)
    params = EnsembleCritic(3, (16, 16)).init(jax.random.PRNGKey(0), obs, act)

    def grads(dtype):
        critic = EnsembleCritic(3, (16, 16), dtype)
        return jax.grad(lambda p: jnp.sum(critic.apply(p, obs, act) ** 2))(params)

    g32, g16 = grads(jnp.float32), grads(jnp.bfloat16)
    for a, b in zip(jax.tree_util.tree_leaves(g32), jax.tree_util.tree_leaves(g16)):
        assert float(jnp.max(jnp.abs(a - b))) <= 0.05 * float(jnp.max(jnp.abs(a)))


def test_a_bfloat16_actor_returns_float32_means_accumulated_in_float32():
    """The output layer takes bfloat16 operands and returns their product accumulated in float32
    plus a float32 bias (a bfloat16 output rounded μ to 8 bits); float32 networks are unchanged."""
    import flax.linen as nn
    import jax
    import jax.numpy as jnp
    import numpy as np

    from enoto.ensemble.networks import OutputDense, TanhGaussianActor

    actor = TanhGaussianActor(3, (16, 16), jnp.bfloat16)
    x = jax.random.normal(jax.random.PRNGKey(1), (64, 11))
    params = actor.init(jax.random.PRNGKey(0), x)
    mean, log_std = actor.apply(params, x)
    assert mean.dtype == log_std.dtype == jnp.float32
    assert (
        np.mean(np.asarray(mean) != np.asarray(mean.astype(jnp.bfloat16).astype(jnp.float32))) > 0.9
    )  # not rounded to bf16
    layer = OutputDense(4, jnp.bfloat16)
    p = layer.init(jax.random.PRNGKey(2), x)
    p = jax.tree_util.tree_map(lambda v: v + 0.0123, p)  # a bias that bfloat16 cannot hold exactly
    exact = np.asarray(x.astype(jnp.bfloat16), np.float64) @ np.asarray(
        p["params"]["kernel"].astype(jnp.bfloat16), np.float64
    )
    np.testing.assert_allclose(
        np.asarray(layer.apply(p, x)), exact + np.asarray(p["params"]["bias"]), rtol=1e-5, atol=1e-6
    )
    dense = nn.Dense(4)  # float32: the same numbers as flax's Dense with the same parameters
    np.testing.assert_array_equal(np.asarray(OutputDense(4).apply(p, x)), np.asarray(dense.apply(p, x)))
