"""One switch at a time on enoto's ``sac`` update, to find where it loses time against SBX's.

    python benchmarks/sac_update_switches.py --hidden 256,256 [--updates 200] [--rounds 3]

The update at ``compare_sbx.py``'s equal settings (N = 10, float32, batch 256, observation 11,
action 3), jitted with its state donated, on one fixed device batch (no host sampling), timed in
one process with the variants interleaved round by round. Variants, each a switch of the plain
update: ``vmap1`` (the loop's path: the update vmapped over a seed axis of size 1),
``nofinite`` (the per-update finite check over every parameter replaced by True), ``shared``
(the first critic layer as one product of the shared (B, in) input with the (N, in, out) kernel
instead of a broadcast to (N, B, in)). The variants swap in their versions of
``sacn.all_finite`` and ``networks.EnsembleDense`` while they are traced; timing only, the
library is unchanged. Prints one JSON line per variant and round.
"""

import argparse
import json
import math
import time

import flax.linen as nn
import jax
import jax.numpy as jnp
from compare_sbx import equal_settings

from enoto import bench
from enoto.agents import learner as learners
from enoto.agents import sacn
from enoto.ensemble import networks
from enoto.run.methods import build_run_config, parse_overrides

PLAIN_DENSE, PLAIN_FINITE = networks.EnsembleDense, sacn.all_finite


class SharedInputDense(PLAIN_DENSE):
    """EnsembleDense whose shared 2-D input meets the kernel in one product, not N batched ones."""

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        if x.ndim != 2 or self.feature_major:
            return PLAIN_DENSE.__call__(self, x)
        fan_in = x.shape[-1]
        kernel = self.param(
            "kernel", networks.torch_default_init(batch_axis=(0,)), (self.num_members, fan_in, self.features)
        )
        bound = 1.0 / math.sqrt(fan_in)
        bias = self.param(
            "bias",
            lambda k, s: jax.random.uniform(k, s, minval=-bound, maxval=bound),
            (self.num_members, self.features),
        )
        return jnp.einsum("bi,nio->nbo", x, kernel) + bias[:, None, :]  # (N, B, out)


def build(variant: str, config, batch: dict):
    """The variant's jitted update, its argument maker and a donated-safe first state."""
    networks.EnsembleDense = SharedInputDense if "shared" in variant else PLAIN_DENSE
    sacn.all_finite = (lambda *a: jnp.bool_(True)) if "nofinite" in variant else PLAIN_FINITE
    learner, key = learners.learner_for(config), jax.random.PRNGKey(0)
    state = learner.create(jax.random.PRNGKey(1), 11, 3, config)
    if "vmap1" in variant:
        state, batch, key = learners.stack([state]), {k: v[None] for k, v in batch.items()}, key[None]

        def step(s):
            return learners.update_seeds(learner, s, batch, key, config)[0]
    else:

        def step(s):
            return sacn.update(s, batch, key, config)[0]

    fn = jax.jit(step, donate_argnums=0)
    state = jax.tree_util.tree_map(lambda x: jnp.array(x, copy=True) if isinstance(x, jax.Array) else x, state)
    state = fn(state)  # compiled while this variant's pieces are in place
    jax.block_until_ready(state)
    networks.EnsembleDense, sacn.all_finite = PLAIN_DENSE, PLAIN_FINITE
    return fn, state


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hidden", default="256,256")
    p.add_argument("--updates", type=int, default=200)
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    settings = parse_overrides(equal_settings(10, [int(h) for h in a.hidden.split(",")], "float32"))
    config = build_run_config("sac", "Hopper-v5", None, preset="cpu", overrides=settings).online
    config, data = bench.prepared_on_synthetic_data(config, 11, 3)
    batch = {k: jnp.asarray(v[: config.batch_size]) for k, v in data.items()}
    variants = ["vmap1", "plain", "plain+nofinite", "plain+shared", "plain+shared+nofinite"]
    built = {v: build(v, config, batch) for v in variants}
    for rnd in range(a.rounds):
        for v in variants:
            fn, state = built[v]
            start = time.perf_counter()
            for _ in range(a.updates):
                state = fn(state)
            jax.block_until_ready(state)
            built[v] = (fn, state)
            rate = a.updates / (time.perf_counter() - start)
            print(json.dumps({"round": rnd, "variant": v, "hidden": a.hidden, "updates_per_sec": round(rate, 1)}))


if __name__ == "__main__":
    main()
