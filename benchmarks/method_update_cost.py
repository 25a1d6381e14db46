"""One offline update of each named method at a preset, timed in turn in one process: its
milliseconds, XLA's count of floating-point operations, and the config's compute dtype, so that
two methods' costs per update compare at equal arithmetic.

    python benchmarks/method_update_cost.py --methods cqln-sacn br --env HalfCheetah-v5 --preset cpu \
        [--set compute_dtype=float32]

The update is the method's offline learner on synthetic data of the environment's sizes
(``enoto.bench.learner_batch``, with Balanced Replay's and Cal-QL's columns), jitted and run once
before ``--updates`` timed calls, its FLOP count ``enoto.bench.update_cost``'s, read after the
timing; the methods alternate for ``--rounds`` rounds. Prints one JSON line per method and round.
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
    overrides = dict(item.split("=", 1) for item in a.set)
    for round_ in range(a.rounds):
        for method in a.methods:
            config = build_run_config(method, a.env, "synthetic.hdf5", preset=a.preset, overrides=overrides).offline
            learner = learners.learner_for(config)
            state = learner.create(jax.random.PRNGKey(0), obs, act, config)
            batch = {k: jnp.asarray(v) for k, v in bench.learner_batch(config.batch_size, obs, act, 0, 1).items()}
            update = jax.jit(learner.update, static_argnames="config")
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
                        "gflop_per_update": round(
                            bench.update_cost(learner, state, batch, config)["gflop_per_update"], 2
                        ),
                    }
                ),
                flush=True,
            )


if __name__ == "__main__":
    main()
