"""Networks: a tanh-Gaussian actor, an N-member ensemble critic in one vectorized module, and
the entropy temperature.

The ensemble keeps every member's weights stacked, kernel shape (N, in, out), so one forward
pass is one batched matrix multiply per layer (CORL's ``VectorizedLinear``; rlpd uses
``nn.vmap`` for the same effect). ``compute_dtype`` sets the dtype of the matrix multiplies
(float32 or bfloat16); parameters, losses and optimiser state always stay in float32.
"""

from __future__ import annotations

import math
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
"""Clipping of the actor's log standard deviation, as d3rlpy 1.x (the reference code) does."""


def torch_default_init(batch_axis=()):
    """U(−1/√fan_in, 1/√fan_in): PyTorch's nn.Linear default, which the reference code uses."""
    return nn.initializers.variance_scaling(1.0 / 3.0, "fan_in", "uniform", batch_axis=batch_axis)


class MLP(nn.Module):
    """ReLU multilayer perceptron with a linear output layer. With a bfloat16 ``dtype`` the hidden
    layers compute in bfloat16 and the output layer takes bfloat16 operands but accumulates and
    returns float32 (:class:`OutputDense`), as the ensemble critic's layers do."""

    hidden_dims: Sequence[int]
    out_dim: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden_dims:
            x = nn.relu(nn.Dense(width, dtype=self.dtype, kernel_init=torch_default_init())(x))
        return OutputDense(self.out_dim, self.dtype, name=f"Dense_{len(self.hidden_dims)}")(x)


class OutputDense(nn.Module):
    """The last dense layer: ``x W + b`` with ``dtype`` operands, accumulated and returned in float32,
    its bias added in float32 (the parameters and their names are ``nn.Dense``'s: kernel U(±1/√fan_in),
    bias 0)."""

    features: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        kernel = self.param("kernel", torch_default_init(), (x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        return jnp.dot(x.astype(self.dtype), kernel.astype(self.dtype), preferred_element_type=jnp.float32) + bias


class EnsembleDense(nn.Module):
    """N independent dense layers applied in one batched matmul; kernel (N, in, out).

    Batch-major (default): input (B, in) (shared by all members) or (N, B, in), output
    (N, B, out). ``feature_major``: input (in, B) or (N, in, B), output (N, out, B)."""

    num_members: int
    features: int
    dtype: jnp.dtype = jnp.float32
    feature_major: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        fan_in = x.shape[-2] if self.feature_major else x.shape[-1]
        kernel = self.param("kernel", torch_default_init(batch_axis=(0,)), (self.num_members, fan_in, self.features))
        bound = 1.0 / math.sqrt(fan_in)
        bias = self.param(
            "bias",
            lambda k, s: jax.random.uniform(k, s, minval=-bound, maxval=bound),
            (self.num_members, self.features),
        )
        if x.ndim == 2:
            x = jnp.broadcast_to(x, (self.num_members, *x.shape))  # (N, B, in) / (N, in, B): keep every dot batched
        if self.feature_major:
            kernel_t = _materialised_transpose(kernel).astype(self.dtype)  # (N, out, in)
            return (
                _bf16_feature_major_matmul(kernel.astype(self.dtype), kernel_t, x.astype(self.dtype)) + bias[:, :, None]
            )
        return _batched_matmul(x.astype(self.dtype), kernel.astype(self.dtype)) + bias[:, None, :]  # (N, B, out)


def _batched_matmul(x: jax.Array, w: jax.Array) -> jax.Array:
    """(N, B, in) @ (N, in, out) -> (N, B, out), accumulated in float32."""
    return jnp.einsum("nbi,nio->nbo", x, w, preferred_element_type=jnp.float32)


def _materialised_transpose(kernel: jax.Array) -> jax.Array:
    """(N, in, out) -> (N, out, in) as an array of its own. XLA folds a plain transpose into the
    dot that reads it, which turns the product into one its CPU backend computes in float32; the
    flattening behind an optimisation barrier keeps the transposed copy (measured: 89 against 51
    GFLOP/s on one core for the feature-major forward product)."""
    n, fan_in, out = kernel.shape
    flat = jax.lax.optimization_barrier(jnp.swapaxes(kernel, 1, 2).reshape(n, out * fan_in))
    return flat.reshape(n, out, fan_in)


@jax.custom_vjp
def _bf16_feature_major_matmul(w: jax.Array, w_t: jax.Array, x: jax.Array) -> jax.Array:
    """Feature-major bf16 layer product: (N, out, in) @ (N, in, B) -> (N, out, B), float32
    accumulation; ``w`` (N, in, out) and its transpose ``w_t`` are both passed so that each of
    the three products contracts the minor axis of its left operand, the layout in which XLA's
    CPU backend keeps bf16 (YNNPACK): forward w_t · x, input gradient w · g, weight gradient
    x · gᵀ contracting over the batch (on this project's Zen 4 CPU: 89, 88 and 165 GFLOP/s on one
    core, against 103, 103 and a float32 fallback at 84 for the batch-major layout)."""
    return jnp.einsum("noi,nib->nob", w_t, x, preferred_element_type=jnp.float32)


def _fm_fwd(w, w_t, x):
    return _bf16_feature_major_matmul(w, w_t, x), (w, w_t, x)


def _fm_bwd(res, g):
    w, w_t, x = res
    g = g.astype(x.dtype)  # (N, out, B)
    dx = jnp.einsum("nio,nob->nib", w, g, preferred_element_type=jnp.float32).astype(x.dtype)
    dw = jnp.einsum("nib,nob->nio", x, g, preferred_element_type=jnp.float32).astype(w.dtype)
    return dw, jnp.zeros_like(w_t), dx  # w_t is w's copy: dw already carries the whole weight gradient


_bf16_feature_major_matmul.defvjp(_fm_fwd, _fm_bwd)


class EnsembleCritic(nn.Module):
    """Q_1..Q_N(s, a): returns shape (N, B) for observations (B, obs) and actions (B, act), or for
    per-member inputs (N, B, obs) and (N, B, act).

    In bfloat16 the hidden activations are kept feature-major, (N, width, B), so that every
    product of the forward and backward pass is one that XLA's CPU backend runs in bfloat16
    (``_bf16_feature_major_matmul``); float32 keeps them batch-major, (N, B, width). The
    parameters are the same in both."""

    num_critics: int
    hidden_dims: Sequence[int]
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, observations: jax.Array, actions: jax.Array) -> jax.Array:
        x = jnp.concatenate([observations, actions], axis=-1)  # (B, obs + act) or (N, B, obs + act)
        feature_major = self.dtype == jnp.bfloat16
        if feature_major:
            x = jnp.swapaxes(x, -1, -2)  # (obs + act, B) or (N, obs + act, B)
        for width in self.hidden_dims:
            x = nn.relu(
                EnsembleDense(self.num_critics, width, self.dtype, feature_major)(x)
            )  # (N, width, B) / (N, B, width)
        q = EnsembleDense(self.num_critics, 1, self.dtype, feature_major)(x)  # (N, 1, B) / (N, B, 1)
        return (q[:, 0, :] if feature_major else q[..., 0]).astype(jnp.float32)  # (N, B)


class TanhGaussianActor(nn.Module):
    """π(a|s) = tanh(u), u ~ N(μ(s), σ(s)²). Returns (μ, log σ), each (B, act)."""

    action_dim: int
    hidden_dims: Sequence[int]
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, observations: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = MLP(self.hidden_dims, 2 * self.action_dim, self.dtype)(observations).astype(jnp.float32)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class Temperature(nn.Module):
    """Entropy temperature α = exp(log α), a single learned scalar."""

    initial_value: float = 1.0

    @nn.compact
    def __call__(self) -> jax.Array:
        log_alpha = self.param("log_alpha", lambda _: jnp.asarray(math.log(self.initial_value), jnp.float32))
        return jnp.exp(log_alpha)


def tanh_log_det(u: jax.Array) -> jax.Array:
    """log(1 − tanh(u)²) per entry, by the stable identity 2 (log 2 − u − softplus(−2u))."""
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def tanh_gaussian_sample(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Reparameterised sample a = tanh(μ + σ ε) and its log-density (tanh change of variables).

    log π(a|s) = Σ_j [log N(u_j; μ_j, σ_j) − log(1 − tanh(u_j)²)], with the stable identity
    log(1 − tanh(u)²) = 2 (log 2 − u − softplus(−2u)). Shapes: (..., act) -> (..., act), (...).
    """
    std = jnp.exp(log_std)
    eps = jax.random.normal(key, mean.shape, mean.dtype)
    u = mean + std * eps
    log_normal = -0.5 * eps**2 - log_std - 0.5 * math.log(2 * math.pi)
    return jnp.tanh(u), jnp.sum(log_normal - tanh_log_det(u), axis=-1)


def tanh_gaussian_log_prob(
    actions: jax.Array, mean: jax.Array, log_std: jax.Array, bound: float = 1.0 - 1e-6
) -> jax.Array:
    """log π(a|s) of given actions under a = tanh(u), u ~ N(μ, σ²): at u = atanh(clip(a, ±bound)),
    Σ_j [log N(u_j; μ_j, σ_j) − log(1 − tanh(u_j)²)] (d3rlpy 1.x's ``squash_action`` at its clip
    1 − 10⁻⁶). Shapes: (..., act) -> (...)."""
    u = jnp.arctanh(jnp.clip(actions, -bound, bound))
    z = (u - mean) * jnp.exp(-log_std)
    log_normal = -0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi)
    return jnp.sum(log_normal - tanh_log_det(u), axis=-1)


def deterministic_action(mean: jax.Array) -> jax.Array:
    """The evaluation action tanh(μ)."""
    return jnp.tanh(mean)


class GaussianActor(nn.Module):
    """π(a|s) = N(tanh(m(s)), σ²) with one learned, state-independent log σ per action dimension,
    not squashed (IQL's policy; AWAC reads the same network as tanh(N(m(s), σ²)) by default, its
    ``policy_distribution``). Returns (mean, log σ): (B, act) and (act,) broadcast.

    ``log_std_parameterization``: "clip" keeps a free parameter p (initially 0) clipped to
    [log_std_min, log_std_max] (the official IQL code); "sigmoid" maps it to
    log_std_min + sigmoid(p) (log_std_max − log_std_min) (d3rlpy's ``use_std_parameter``)."""

    action_dim: int
    hidden_dims: Sequence[int]
    log_std_min: float = -5.0
    log_std_max: float = 2.0
    log_std_parameterization: str = "clip"
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, observations: jax.Array) -> tuple[jax.Array, jax.Array]:
        mean = jnp.tanh(MLP(self.hidden_dims, self.action_dim, self.dtype)(observations).astype(jnp.float32))
        p = self.param("log_std", nn.initializers.zeros, (self.action_dim,))
        if self.log_std_parameterization == "sigmoid":
            log_std = self.log_std_min + jax.nn.sigmoid(p) * (self.log_std_max - self.log_std_min)
        else:
            log_std = jnp.clip(p, self.log_std_min, self.log_std_max)
        return mean, jnp.broadcast_to(log_std, mean.shape)


class ValueNetwork(nn.Module):
    """V(s): returns (B,) for observations (B, obs)."""

    hidden_dims: Sequence[int]
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, observations: jax.Array) -> jax.Array:
        return MLP(self.hidden_dims, 1, self.dtype)(observations)[..., 0].astype(jnp.float32)


def gaussian_log_prob(actions: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Σ_j log N(a_j; mean_j, σ_j²). Shapes: (..., act) -> (...)."""
    z = (actions - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi), axis=-1)
