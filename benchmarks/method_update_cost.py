"""One offline update of each named method at a preset, timed in turn in one process: its
milliseconds, XLA's count of floating-point operations, and the config's compute dtype, so that
two methods' costs per update compare at equal arithmetic.

    python benchmarks/method_update_cost.py --methods cqln-sacn br --env HalfCheetah-v5 --preset cpu \
        [--set compute_dtype=float32]

The update is the method's offline learner on synthetic data of the environment's sizes
(``enoto.bench.synthetic_data``, with Balanced Replay's density-ratio columns), jitted and run
once before ``--updates`` timed calls; the methods alternate for ``--rounds`` rounds. Prints one
JSON line per method and round.
"""

import argparse
import json
import time

import gymnasium as gym
import jax
import jax.numpy as jnp

from enoto import bench
from enoto.agents import learner as learners
from enoto.run.methods import build_run_config


def _batch(size: int, obs: int, act: int) -> dict:
    batch = bench.synthetic_data(size, obs, act, seed=0)
    other = bench.synthetic_data(size, obs, act, seed=1)
    for side in ("offline", "online"):  # Balanced Replay's density-ratio samples
        batch[f"ratio_{side}_observations"], batch[f"ratio_{side}_actions"] = other["observations"], other["actions"]
    batch["returns_to_go"] = 20.0 * other["rewards"]  # Cal-QL's bound
    return {k: jnp.asarray(v) for k, v in batch.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--methods", nargs="+", default=["cqln-sacn", "br"])
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--preset", default="cpu")
    p.add_argument("--updates", type=int, default=30)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument(
        "--set", nargs="*", default=[], metavar="KEY=VALUE", help="settings for every method, as enoto's --set"
    )
    a = p.parse_args()
    env = gym.make(a.env)
    obs, act = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    for round_ in range(a.rounds):
        for method in a.methods:
            overrides = dict(item.split("=", 1) for item in a.set)
            config = build_run_config(method, a.env, "synthetic.hdf5", preset=a.preset, overrides=overrides).offline
            learner = learners.learner_for(config)
            state = learner.create(jax.random.PRNGKey(0), obs, act, config)
            batch = _batch(config.batch_size, obs, act)
            update = jax.jit(learner.update, static_argnames="config")
            cost = update.lower(state, batch, jax.random.PRNGKey(1), config=config).compile().cost_analysis()
            cost = cost[0] if isinstance(cost, list) else cost
            state, _ = update(state, batch, jax.random.PRNGKey(1), config=config)
            jax.block_until_ready(state)
            start = time.perf_counter()
            for i in range(a.updates):
                state, _ = update(state, batch, jax.random.PRNGKey(2 + i), config=config)
            jax.block_until_ready(state)
            seconds = (time.perf_counter() - start) / a.updates
            print(
                json.dumps(
                    {
                        "round": round_,
                        "method": method,
                        "learner": learner.name,
                        "compute_dtype": getattr(config, "compute_dtype", None),
                        "batch_size": config.batch_size,
                        "ms_per_update": round(1000 * seconds, 1),
                        "gflop_per_update": round(float(cost.get("flops", 0.0)) / 1e9, 2),
                    }
                ),
                flush=True,
            )


if __name__ == "__main__":
    main()
