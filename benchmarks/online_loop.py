"""The online loop's speed against its pure update rate, in one process.

    python benchmarks/online_loop.py [--method scratch] [--env Hopper-v5] [--steps 4000] [--seeds 1]

Runs the online phase of ``--method`` (``cpu`` preset: 2 × 128 layers, N = 10, UCB over 10
candidate actions for ENOTO's learner) with evaluations off, and reads its environment steps
per second between the first log line after ``learning_starts`` and the last one (one update per
step there). Then times the same learner's update alone in the same process: one jitted call
per update on host-sampled batches, the loop's update path without acting, environment or
buffer writes. Prints both and their ratio as one JSON line.
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from enoto import bench
from enoto.agents import learner as learners
from enoto.experiment import run_experiments
from enoto.methods import build_run_config


def loop_rate(method: str, env: str, steps: int, seeds: int, log_interval: int) -> tuple[float, object]:
    runs = [build_run_config(method, env, None, seed=s, preset="cpu", online_steps=steps,
                             overrides={"online_eval_interval": 10 * steps, "log_interval": log_interval,
                                        "eval_episodes": 1}) for s in range(seeds)]
    with tempfile.TemporaryDirectory() as tmp:
        outs = [Path(tmp) / f"s{s}" for s in range(seeds)]
        run_experiments(runs, outs, phases=("online",), progress=False)
        logs = [json.loads(line) for line in (outs[0] / "metrics.jsonl").read_text().splitlines()]
    start = runs[0].learning_starts + log_interval
    train = [r for r in logs if r.get("kind") == "train" and r.get("phase") == "online" and r["step"] >= start]
    first, last = train[0], train[-1]
    seconds = last["step"] / last["env_steps_per_sec"] - first["step"] / first["env_steps_per_sec"]
    return (last["step"] - first["step"]) / seconds, runs[0]


def update_rate(run, observation_dim: int, action_dim: int, seeds: int, updates: int) -> float:
    config = run.online
    learner = learners.learner_for(config)
    states = learners.stack([learner.create(jax.random.PRNGKey(k), observation_dim, action_dim, config)
                             for k in range(seeds)])
    data = bench.synthetic_data(run.buffer_capacity // 10, observation_dim, action_dim)
    rng = np.random.default_rng(0)
    keys = jax.random.split(jax.random.PRNGKey(1), seeds)

    def call(states, i):
        idx = rng.integers(0, len(data["rewards"]), (seeds, config.batch_size))
        batch = {k: v[idx] for k, v in data.items()}
        return learners.update_seeds(learner, states, batch, jax.vmap(lambda k: jax.random.fold_in(k, i))(keys), config)[0]

    states = jax.block_until_ready(call(states, 10**6))  # compile, with a key the timed calls do not use
    start = time.perf_counter()
    for i in range(updates):
        states = call(states, i)
    jax.block_until_ready(states)
    return updates / (time.perf_counter() - start)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--method", default="scratch")
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--log-interval", type=int, default=500)
    p.add_argument("--updates", type=int, default=1000, help="updates timed for the pure rate")
    a = p.parse_args()
    import gymnasium as gym

    env = gym.make(a.env)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    loop, run = loop_rate(a.method, a.env, a.steps, a.seeds, a.log_interval)
    pure = update_rate(run, obs_dim, act_dim, a.seeds, a.updates)
    print(json.dumps({"method": a.method, "env": a.env, "seeds": a.seeds, "loop_env_steps_per_sec": round(loop, 1),
                      "pure_updates_per_sec": round(pure, 1), "ratio": round(loop / pure, 3),
                      "utd_ratio": run.utd_ratio}))


if __name__ == "__main__":
    main()
